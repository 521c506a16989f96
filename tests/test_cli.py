"""The suction command: its output, and errors as one clear line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli.main import main
from helpers import write_tiny_episode


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    captured = capsys.readouterr()
    return int(exit_info.value.code or 0), captured.out, captured.err


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.startswith("suction-toolkit ")
    code, out, _ = run(["--help"], capsys)
    assert code == 0 and "episode" in out


def test_episode_info_text_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    written = write_tiny_episode(tmp_path / "a.mcap", 4, seed=3)
    write_tiny_episode(tmp_path / "b.mcap", 2, seed=4, source="real")
    code, out, _ = run(["episode", "info", str(tmp_path / "a.mcap")], capsys)
    successes = sum(a.vacuum.held for a in written)
    assert code == 0
    assert f"attempts    4  successes {successes}" in out
    assert "/camera/depth/image_raw (4)" in out
    code, out, _ = run(
        ["episode", "info", "--json", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")], capsys
    )
    rows = json.loads(out)
    assert [r["attempts"] for r in rows] == [4, 2]
    assert [r["source"] for r in rows] == ["sim", "real"]
    assert rows[0]["success_rate"] == pytest.approx(successes / 4)
    assert rows[0]["format_version"] == "1.0" and rows[0]["complete"] is True
    assert "/sim/ground_truth" not in rows[1]["channels"]


def test_bad_file_is_one_line_and_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"definitely not mcap")
    code, out, err = run(["episode", "info", str(bad)], capsys)
    assert code == 1 and out == ""
    assert err.strip() == f"error: {bad}: not an MCAP file"
    assert "Traceback" not in err


def test_cut_file_is_summarised_with_a_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "cut.mcap"
    write_tiny_episode(path, 4)
    path.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    code, out, err = run(["episode", "info", "--json", str(path)], capsys)
    row = json.loads(out)[0]
    assert code == 0 and 0 < row["attempts"] < 4 and row["complete"] is False
    assert err.startswith("warning: ") and "complete attempts" in err


def test_synth_writes_a_readable_episode(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "synth.mcap"
    code, out, _ = run(["episode", "synth", "--out", str(path), "--attempts", "3", "--seed", "1"], capsys)
    assert code == 0 and "wrote 3 attempts" in out
    code, out, _ = run(["episode", "info", "--json", str(path)], capsys)
    assert json.loads(out)[0]["attempts"] == 3
    code, _, err = run(["episode", "synth", "--out", str(path)], capsys)
    assert code == 1 and "exists" in err


def test_usage_error_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, _err = run(["episode", "info"], capsys)
    assert code == 2
