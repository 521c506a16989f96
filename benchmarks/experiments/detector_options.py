"""Detector settings compared in real picks: a run's networks of one round, the run's own final
scenes, one or more variants of its detector settings.

    .venv/bin/python benchmarks/experiments/detector_options.py RUN --out DIR [--round R]
        --variant NAME[:KEY=VALUE,...] [--variant ...] [--objects seen unseen] [--picks N]

A variant overrides the run's ``LearnConfig.detector`` (the ``DetectorConfig`` its greedy picks
and tests used) by key: a ``PointRules`` field (``max_planarity_mm``) changes its ``rules``, any other
key a ``DetectorConfig`` field (``selection``, ``top_regions``): ``--variant paper`` is the run's own
detector, ``--variant strict:max_planarity_mm=1.0`` its curvature rule at 1 mm, ``--variant
whole:mode=full-coverage`` SGPA-Net over the whole bin (``mode`` picks the detector mode; ``none``
is Python's None). Every variant plays the scenes of the run's final test (seed ``FINAL_SEED``,
``final_picks`` picks unless ``--picks``) with round R's networks (the last trained round by
default), so the settings are the only difference. Reruns resume: finished evaluations are read
back from DIR/RUN/rRR/NAME/OBJECTS.

Prints Markdown: success with its interval and the failures by outcome per variant, and the picks
held from a fresh view (an episode's first pick, or after one that held) and after a failed pick;
then, over each variant's picks, the curvature rules' measures of the lip's gap (``PointRules.lip_gap_m``,
``ring_gap_m``) at the picked pixel against what the simulator measured there (``planarity_m``), for the picks that held
and for the ``not_planar`` failures (what a stricter rule would catch and what it would cost); and
the clearance rule's measure (``PointRules.obstacle_m``) at the picked pixel, by outcome.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from suction_data.dataset.point_rules import Pinhole, PointRules
from suction_data.episode import read_episode
from suction_data.errors import SuctionError
from suction_data.settings import override, to_table
from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, make_eval_policy
from suction_loop.learn import FINAL_SEED, last_trained_round, loop_cup
from suction_train.detector_config import DetectorConfig
from suction_train.errors import TrainError

#: The ``PointRules`` fields: a variant's key among them changes ``DetectorConfig.rules``.
RULE_KEYS = frozenset(f.name for f in fields(PointRules))
#: Old ``TwoStepDetector`` keywords named otherwise in ``DetectorConfig``.
RENAMED = {"kernel_name": "kernel"}


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME[:KEY=VALUE,...]`` -> (name, keywords); values are read as int, float, None, true or
    false, or text."""
    name, _, rest = text.partition(":")
    kw: dict[str, Any] = {}
    for item in filter(None, rest.split(",")):
        key, sep, raw = item.partition("=")
        if not sep:
            raise TrainError(f"variant {text!r}: {item!r} is not KEY=VALUE")
        value: Any = raw
        if raw.lower() == "none":
            value = None
        elif raw.lower() in ("true", "false"):
            value = raw.lower() == "true"
        else:
            for cast in (int, float):
                try:
                    value = cast(raw)
                    break
                except ValueError:
                    pass
        kw[key] = value
    if not name:
        raise TrainError(f"variant {text!r} has no name")
    return name, kw


def apply_variant(config: DetectorConfig, kw: dict[str, Any]) -> tuple[str, DetectorConfig]:
    """(the detector mode, ``config`` changed by ``kw``): ``parse_variant``'s keywords, the old flat
    ``TwoStepDetector`` keywords, mapped onto ``DetectorConfig``: a ``PointRules`` field goes to
    ``rules``, ``mode`` (default ``two-step``) stays apart, any other key is a ``DetectorConfig`` field."""
    kw = dict(kw)
    mode = kw.pop("mode", "two-step")
    for key, value in kw.items():
        key = RENAMED.get(key, key)
        path = ["rules", key] if key in RULE_KEYS else [key]
        try:
            config = override(config, path, value, "variant")
        except SuctionError as exc:
            raise TrainError(str(exc)) from None
    return str(mode), config


def round_folder(run: Path, r: int | None) -> Path:
    if r is None:
        return last_trained_round(run)
    folder = run / "rounds" / f"r{r:02d}"
    if not (folder / "fre" / "model.safetensors").exists():
        raise TrainError(f"{folder} has no trained FRE-Net")
    return folder


def evaluate(
    run: Path, rd: Path, folder: Path, kw: dict[str, Any], side: str, picks: int | None
) -> PolicyResult:
    """Round folder ``rd``'s networks with the run's detector settings overridden by ``kw``, in the
    run's final ``side`` scenes; episodes and ``result.json`` in ``folder`` (read back if there)."""
    config = from_toml(run / "learn.toml")
    done = folder / "result.json"
    if done.exists():
        return PolicyResult.from_json(json.loads(done.read_text()))
    mode, settings = apply_variant(config.detector, kw)
    cup = loop_cup(config)
    det = make_eval_policy(mode, rd / "sgpa", rd / "fre", settings, cup_diameter_mm=cup.diameter_mm)
    objects = config.collect.objects if side == "seen" else config.collect.unseen_objects
    result = evaluate_policy(det, mode, objects=objects, picks=picks or config.loop.final_picks,
                             seed=FINAL_SEED, out=folder / "episodes", cup=cup)  # fmt: skip
    (folder / "settings.json").write_text(
        json.dumps({"mode": mode, **to_table(settings)}, indent=1, sort_keys=True)
    )
    done.write_text(json.dumps(result.to_json(), indent=1, sort_keys=True))
    return result


def pick_geometry(episodes: Path, cup_diameter_mm: float) -> dict[str, np.ndarray]:
    """Per pick of the episodes: the curvature rules' lip gaps (mm; the quadric's and the lip's
    circle's, ``PointRules.lip_gap_m`` and ``ring_gap_m``), the simulator's
    planarity there (mm, NaN unless measured), the clearance rule's highest pixel in reach above
    the pick (mm, ``PointRules.obstacle_m``), and the outcome."""
    rules = PointRules.off(cup_diameter_mm=cup_diameter_mm, floor_margin_m=0.01, max_planarity_mm=1.5,
                           max_obstacle_mm=10.0)  # fmt: skip
    rows: dict[str, list] = {"lip_gap": [], "ring_gap": [], "planarity": [], "obstacle": [], "outcome": []}
    for path in sorted(episodes.glob("*.mcap")):
        for a in read_episode(path).attempts:
            k, depth, pixel = a.frame.intrinsics, a.frame.depth.metres(), np.array([a.action.pixel])
            camera = Pinhole(k.fx, k.fy, k.cx, k.cy)
            pose = None if a.frame.extrinsics is None else a.frame.extrinsics.matrix
            rows["lip_gap"].append(rules.lip_gap_m(depth, camera, pixel)[0] * 1000)
            rows["ring_gap"].append(rules.ring_gap_m(depth, camera, pixel)[0] * 1000)
            rows["obstacle"].append(rules.obstacle_m(depth, camera, pose, pixel)[0] * 1000)
            sim = a.sim
            rows["planarity"].append(sim.values.get("planarity_m", np.nan) * 1000 if sim else np.nan)
            rows["outcome"].append(sim.outcome if sim else ("held" if a.vacuum.held else "failed"))
    return {key: np.array(values) for key, values in rows.items()}


def after_outcome(episodes: Path) -> dict[str, list[int]]:
    """[held, picks] of the picks that start from a fresh view (an episode's first, or after a
    pick that held) and of those after a failed pick, in which the scene may not have moved."""
    counts = {"fresh": [0, 0], "after a failure": [0, 0]}
    for path in sorted(episodes.glob("*.mcap")):
        before = True
        for a in read_episode(path).attempts:
            cell = counts["fresh" if before else "after a failure"]
            cell[0] += int(a.vacuum.held)
            cell[1] += 1
            before = a.vacuum.held
    return counts


def _share(values: np.ndarray, above: float) -> str:
    return f"{(values > above).sum()}/{len(values)}" if len(values) else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--round", type=int, help="the last trained round by default")
    parser.add_argument("--variant", action="append", required=True, help="NAME[:KEY=VALUE,...]")
    parser.add_argument("--objects", nargs="+", default=["seen"], choices=["seen", "unseen"])
    parser.add_argument("--picks", type=int)
    parser.add_argument("--cup-mm", type=float, default=20.0, help="the cup's diameter, as the detector's")
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.75, 1.0, 1.25, 1.5])
    args = parser.parse_args()
    variants = [parse_variant(v) for v in args.variant]
    for _, kw in variants:  # a bad key fails here, before any picks
        apply_variant(DetectorConfig(), kw)
    rd = round_folder(args.run, args.round)
    print(f"{args.run} round {rd.name}\n")
    print("| variant | objects | success | 95 % CI | failures | decision ms (median) | held, fresh view "
          "| held, after a failure |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for name, kw in variants:
        for side in args.objects:
            r = evaluate(args.run, rd, args.out / args.run.name / rd.name / name / side, kw, side, args.picks)
            lo, hi = r.ci95
            fails = ", ".join(f"{o} {n}" for o, n in sorted(r.outcomes.items()) if o != "held")
            ms = r.decision_ms.get("total", {}).get("median", float("nan"))
            split = after_outcome(args.out / args.run.name / rd.name / name / side / "episodes")
            fresh, after = (f"{k}/{n}" for k, n in split.values())
            print(f"| {name} | {side} | {r.success_rate:.1%} ({r.successes}/{r.picks}) | "
                  f"{lo:.1%} - {hi:.1%} | {fails} | {ms:.0f} | {fresh} | {after} |", flush=True)  # fmt: skip
    cols = " | ".join(f"> {t:g} mm" for t in args.thresholds)
    geometry = {
        (name, side): pick_geometry(
            args.out / args.run.name / rd.name / name / side / "episodes", args.cup_mm
        )
        for name, _ in variants
        for side in args.objects
    }
    med = lambda x: f"{np.nanmedian(x):.2f}" if len(x) else "-"  # noqa: E731
    for key, what in (("lip_gap", "The curvature rule's predicted lip gap (the quadric's)"),
                      ("ring_gap", "The lip's gap on the depth at its circle, less the noise (``ring_gap_m``)")):  # fmt: skip
        print(f"\n{what} at the picked pixel: median, and how many exceed each threshold.\n")
        print(f"| variant | objects | picks | median, held | median, not_planar | "
              f"simulator's planarity of not_planar (median) | held: {cols} | not_planar: {cols} |")  # fmt: skip
        print("|---|---|---|---|---|---|" + "---|" * 2 * len(args.thresholds))
        for (name, side), g in geometry.items():
            o, pred = g["outcome"], g[key]
            held, bad = pred[o == "held"], pred[o == "not_planar"]
            row = " | ".join(_share(held, t) for t in args.thresholds)
            row2 = " | ".join(_share(bad, t) for t in args.thresholds)
            print(f"| {name} | {side} | {len(o)} | {med(held)} | {med(bad)} | {med(g['planarity'][o == 'not_planar'])} "
                  f"| {row} | {row2} |")  # fmt: skip
    print(
        "\nThe clearance rule's highest pixel within the cup's reach above the picked pixel, by outcome (mm).\n"
    )
    print("| variant | objects | outcome | picks | 10th / 50th / 90th percentile | over 10 mm |")
    print("|---|---|---|---|---|---|")
    for (name, side), g in geometry.items():
        for outcome in sorted(set(g["outcome"])):
            h = g["obstacle"][g["outcome"] == outcome]
            q = " / ".join(f"{x:.1f}" for x in np.nanpercentile(h, [10, 50, 90]))
            print(f"| {name} | {side} | {outcome} | {len(h)} | {q} | {_share(h, 10.0)} |")


if __name__ == "__main__":
    main()
