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
    assert rows[0]["format_version"] == "1.1" and rows[0]["complete"] is True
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
    # The table says it once, in its INCOMPLETE line, and does not repeat it as a warning.
    code, out, err = run(["episode", "info", str(path)], capsys)
    assert code == 0 and out.count("complete attempts") == 1 and "INCOMPLETE" in out and err == ""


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


def test_build_dataset_info_and_validate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from suction_data.synthetic import write_synthetic_episode

    eps = tmp_path / "episodes"
    for i in range(3):
        write_synthetic_episode(eps / f"ep-{i}.mcap", 4, seed=i)
    (tmp_path / "broken.mcap").write_bytes(b"oops")
    ds = tmp_path / "ds"
    code, out, err = run(["build-dataset", str(eps), str(tmp_path / "broken.mcap"), "--out", str(ds)], capsys)
    assert code == 0 and "added 3 episodes" in out and "12 attempts" in out
    assert "warning: broken.mcap" in err
    # Nothing readable exits 1 with one line, instead of 0 and an empty dataset.
    code, _, err = run(["build-dataset", str(tmp_path / "broken.mcap"), "--out", str(tmp_path / "empty")], capsys)
    assert code == 1 and err.splitlines()[-1].startswith("error: none of the 1 episode(s) could be read")
    code, out, _ = run(["build-dataset", str(eps), "--out", str(ds)], capsys)
    assert code == 0 and "added 0 episodes (3 already present, 0 unreadable)" in out
    # An option the dataset was built with is no change; one it was not is refused by name.
    code, out, _ = run(["build-dataset", str(eps), "--out", str(ds), "--val-fraction", "0.3"], capsys)
    assert code == 0 and "added 0 episodes" in out
    paper = tmp_path / "paper-labels"
    code, _, _ = run(["build-dataset", str(eps / "ep-0.mcap"), "--out", str(paper), "--fre-label", "good-fraction"], capsys)
    code, out, _ = run(["build-dataset", str(eps / "ep-1.mcap"), "--out", str(paper), "--val-fraction", "0.3"], capsys)
    assert code == 0 and "added 1 episodes" in out  # the other options stay the dataset's
    code, _, err = run(["build-dataset", str(eps), "--out", str(ds), "--val-fraction", "0.2"], capsys)
    assert code == 1 and "val_fraction=0.3, not 0.2" in err
    held = tmp_path / "held"
    one = [str(eps / "ep-0.mcap"), str(eps / "ep-1.mcap")]  # the held-out one need not be listed twice
    code, out, _ = run(["build-dataset", *one, "--out", str(held), "--val-episode", str(eps / "ep-2.mcap")], capsys)
    assert code == 0 and "added 3 episodes" in out
    manifest = json.loads((held / "manifest.json").read_text())
    (entry,) = [e for e in manifest["episodes"] if e["name"] == "ep-2.mcap"]
    assert set(entry["counts"]) == {"val"} and len(manifest["split"]["val_episodes"]) == 1
    # A probes-only episode named twice (listed and as --probes-only) is built once, its picks left out.
    code, out, _ = run(["build-dataset", *one, "--out", str(tmp_path / "probes-only"), "--probes-only", one[0]], capsys)
    assert code == 0 and "added 2 episodes" in out and "left out (probes only)" in out
    manifest = json.loads((tmp_path / "probes-only" / "manifest.json").read_text())
    (entry,) = [e for e in manifest["episodes"] if e["name"] == "ep-0.mcap"]
    assert entry["picks_left_out"] == entry["attempts"] > 0 and len(manifest["build_config"]["probes_only"]) == 1
    strided = tmp_path / "strided"
    code, _, _ = run(["build-dataset", str(eps / "ep-0.mcap"), "--out", str(strided), "--fre-every", "3"], capsys)
    assert code == 0 and json.loads((strided / "manifest.json").read_text())["build_config"]["fre_frame_every"] == 3
    code, _, err = run(["build-dataset", str(eps / "ep-1.mcap"), "--out", str(strided), "--fre-every", "2"], capsys)
    assert code == 1 and "fre_frame_every=3, not 2" in err
    code, out, _ = run(["dataset", "info", str(ds)], capsys)
    assert code == 0 and "episodes      3 (1 skipped)" in out
    code, out, _ = run(["dataset", "info", "--json", str(ds)], capsys)
    assert json.loads(out)["counts"]["attempts_used"] == 12
    code, out, _ = run(["dataset", "validate", str(ds)], capsys)
    assert code == 0 and ": ok (" in out
    # A file where a folder must be is one line naming it, not a traceback.
    code, _, err = run(["build-dataset", str(eps), "--out", str(eps / "ep-0.mcap")], capsys)
    assert code == 1 and err.strip().splitlines()[-1].startswith(f"error: {eps / 'ep-0.mcap'}")
    assert "Traceback" not in err
    code, _, err = run(["train", "sgpa", str(ds), "--preset", "smoke", "--out", str(eps / "ep-0.mcap")], capsys)
    assert code == 1 and err.strip().splitlines()[-1].startswith("error: ") and "Traceback" not in err
    # Ranking regions is FRE's: an SGPA run keeping its best-region epoch is refused by name.
    args = ["train", "sgpa", str(ds), "--preset", "smoke", "--keep", "best-region", "--out", str(tmp_path / "r")]
    code, _, err = run(args, capsys)
    assert code == 1 and "keep='best-region'" in err and not (tmp_path / "r").exists()
    code, _, err = run([*args[:5], "--loss", "rank", "--out", str(tmp_path / "r")], capsys)
    assert code == 1 and "fre_loss='rank'" in err and not (tmp_path / "r").exists()
    next(ds.glob("sgpa/*/*.parquet")).write_bytes(b"tampered")
    code, _, err = run(["dataset", "validate", str(ds)], capsys)
    assert code == 1 and "problem: sgpa/" in err and err.strip().endswith("1 problem(s) found")
    # Training on the damaged dataset says so, and leaves no run folder behind.
    code, _, err = run(["train", "sgpa", str(ds), "--preset", "smoke", "--out", str(tmp_path / "run")], capsys)
    assert code == 1 and "suction dataset validate" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_bad_build_option_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from suction_data.synthetic import write_synthetic_episode

    write_synthetic_episode(tmp_path / "ep.mcap", 2)
    code, _, err = run(["build-dataset", str(tmp_path / "ep.mcap"), "--out", str(tmp_path / "ds"), "--split-by", "frame"], capsys)
    assert code == 1 and err.startswith("error: build config split_by='frame'")
    code, _, err = run(["build-dataset", str(tmp_path / "ep.mcap"), "--out", str(tmp_path / "ds"), "--fre-label", "mean"], capsys)
    assert code == 1 and err.startswith("error: build config fre_label='mean'") and len(err.strip().splitlines()) == 1
    args = ["build-dataset", str(tmp_path / "ep.mcap"), "--out", str(tmp_path / "ds"), "--fre-label", "good-fraction", "--no-point-rules"]
    code, _, err = run(args, capsys)
    config = json.loads((tmp_path / "ds" / "manifest.json").read_text())["build_config"]
    assert code == 0 and config["fre_label"] == "good-fraction" and config["fre_point_rules"] is False


def test_long_commands_print_plain_progress_lines_where_stderr_is_not_a_terminal() -> None:
    import io

    from rich.console import Console

    from cli.console import PlainProgress

    sink = io.StringIO()
    with PlainProgress(console=Console(file=sink, force_terminal=False), every=0.0) as bar:
        task = bar.add_task("r01.collect", total=4, info="success 50%", left_s=None)
        for i in range(4):
            bar.update(task, completed=i + 1)
    lines = [x for x in sink.getvalue().splitlines() if x.startswith("r01.collect:")]
    assert lines[0] == "r01.collect: 1/4 (25%), success 50%" and lines[-1].startswith("r01.collect: 4/4 (100%)")
    quiet = io.StringIO()
    with PlainProgress(console=Console(file=quiet, force_terminal=False), every=3600.0) as bar:
        task = bar.add_task("r01.collect", total=4)
        bar.update(task, completed=1)
    assert "r01.collect:" not in quiet.getvalue()  # one line per interval at most


def test_ctrl_c_says_how_to_continue(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli import main as entry

    assert entry.interrupted_line(["collect", "--out", "a b", "--picks", "8"]) == (
        "interrupted; what was finished is kept, continue with: suction collect --out 'a b' --picks 8 --resume"
    )
    assert entry.interrupted_line(["learn", "--out", "r"]).endswith("continue with: suction learn --out r")
    assert entry.interrupted_line(["dataset", "info", "x"]) == "interrupted"

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("suction_data.dataset.build_dataset", stopped)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "eps").mkdir()
    (tmp_path / "eps" / "a.mcap").write_bytes(b"")
    with pytest.raises(SystemExit) as exit_:
        entry.main(["build-dataset", "eps", "--out", "ds"])
    assert exit_.value.code == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "interrupted; what was finished is kept, continue with: suction build-dataset eps --out ds"
    )
