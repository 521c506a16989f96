"""``suction collect`` end to end through the CLI."""

from __future__ import annotations

from typer.testing import CliRunner

from cli.main import app
from suction_data.episode import read_episode

runner = CliRunner()


def test_collect_writes_episodes_and_reports(tmp_path):
    out = tmp_path / "run"
    args = ["collect", "--out", str(out), "--picks", "4", "--objects", "primitives", "--seed", "3",
            "--rearrange-every", "4", "--min-objects", "5", "--max-objects", "6",
            "--created", "2026-01-01T00:00:00+00:00"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "wrote 4 attempts in 1 episodes" in result.output
    ep = read_episode(out / "episode-00000.mcap")
    assert len(ep.attempts) == 4 and ep.meta.seed == 3
    again = runner.invoke(app, [*args, "--resume"])
    assert again.exit_code == 0 and "4 kept from before" in again.output
    # The seal surface is part of what a resume must match, and a bad one is a clear error.
    other = runner.invoke(app, [*args, "--resume", "--seal-surface", "collision"])
    assert other.exit_code == 1 and "the lip was probed on the visual surface" in str(other.exception)
    bad = runner.invoke(app, [*args[:2], str(tmp_path / "bad"), *args[3:], "--seal-surface", "hull"])
    assert bad.exit_code == 1 and "seal surface must be 'visual' or 'collision'" in str(bad.exception)


def test_collect_bad_catalog_is_one_line_error(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", "from cli.main import main; main()", "collect", "--out", str(tmp_path / "x"),
         "--objects", "no-such"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith("error: unknown object catalog 'no-such'")
    assert "Traceback" not in proc.stderr
