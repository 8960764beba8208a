"""The tactile memory's learning curve: runs per BO kind -> transfer metrics and campaign success.

    python scripts/learning_curve.py --logs logs/train --runs 10 20 40 --out logs/curve \
        [--reuse 40=models] [--no-campaign]

For each count N, the six models are trained on at most N labelled runs per model (spread
over processes and training positions, ``blendctl train --max-runs N``) with the *same*
windows per segment and epochs as the 40-run models (so a point differs in its data only, and
costs in proportion to it); ``--reuse N=DIR`` takes the models of a point from DIR instead
(e.g. the shipped ones). Then ``blendctl campaign --methods learned --models DIR`` runs the
paper's protocol (seeds 1-10, the five variants at A and B) with them. Nothing here is tuned:
the counts are fixed beforehand and every point is reported.

Prints a Markdown table: N; per model the leave-one-position-out early fires, misses and
median delay; the learned success per variant and position. Writes OUT/curve.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from blendctl.memory.dataset import load_runs, select_runs
from blendctl.memory.model import load_model, save_model
from blendctl.memory.train import (
    TARGET_EPOCHS,
    TrainConfig,
    model_plan,
    plan_sampling,
    train_many,
)
from blendctl.vocabulary import MODEL_NAMES

CLI = [sys.executable, "-m", "blendctl.cli"]


def train_point(logs: Path, n: int, out: Path) -> None:
    """Train the six models on at most ``n`` runs each, with the 40-run sampling, into ``out``."""
    runs = load_runs(logs)
    base = TrainConfig()
    plans = [
        model_plan(m, select_runs(runs, m, base.seed, base.max_runs), base, TARGET_EPOCHS)
        for m in MODEL_NAMES
    ]
    sampling = plan_sampling(base.budget_s, base.workers, plans, TARGET_EPOCHS)
    cfg = TrainConfig(max_runs=n, sampling=sampling, max_epochs=TARGET_EPOCHS)
    out.mkdir(parents=True, exist_ok=True)

    def save(result: Any) -> None:
        save_model(out / result.sidecar["model"], result.model, result.sidecar)
        print(f"  N={n}: {result.sidecar['model']} trained", file=sys.stderr)

    train_many(list(MODEL_NAMES), runs, cfg, on_model=save)


def campaign(models: Path, out: Path, run: bool = True) -> dict[str, str]:
    """Learned success per 'variant position' of the default campaign with ``models`` (run into
    ``out``, or read from the campaign already there when ``run`` is false)."""
    if run:
        args = [*CLI, "campaign", "--methods", "learned", "--models", str(models), "--out", str(out)]
        subprocess.run(args, check=True)
    counts: dict[str, list[int]] = {}
    for result in sorted((out / "runs").glob("*/*-learned-s*.json")):
        data = json.loads(result.read_text(encoding="utf-8"))
        key = f"{result.parent.name} {result.name.split('-')[0]}"
        ok, total = counts.setdefault(key, [0, 0])
        counts[key] = [ok + bool(data["success"]), total + 1]
    return {k: f"{ok}/{total}" for k, (ok, total) in sorted(counts.items())}


def lopo(models: Path) -> dict[str, dict[str, Any]]:
    """Per model: runs used and the leave-one-position-out totals from its sidecar."""
    out = {}
    for m in MODEL_NAMES:
        _, side = load_model(models / m)
        total = side["lopo"]["total"]
        out[m] = {"runs": side["training_data"]["selected_of"], **total}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", type=Path, default=Path("logs/train"))
    ap.add_argument("--runs", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--out", type=Path, default=Path("logs/curve"))
    ap.add_argument("--reuse", action="append", default=[], help="N=DIR: take point N's models from DIR")
    ap.add_argument(
        "--campaign-from",
        action="append",
        default=[],
        help="N=DIR: read point N's learned runs from a campaign in DIR",
    )
    ap.add_argument("--no-campaign", action="store_true")
    args = ap.parse_args(argv)
    reuse = {int(k): Path(v) for k, v in (item.split("=", 1) for item in args.reuse)}
    done = {int(k): Path(v) for k, v in (item.split("=", 1) for item in args.campaign_from)}
    rows = []
    for n in args.runs:
        models = reuse.get(n, args.out / f"models-{n}")
        if n not in reuse and not all((models / f"{m}.json").is_file() for m in MODEL_NAMES):
            train_point(args.logs, n, models)
        row: dict[str, Any] = {"n": n, "models": str(models), "lopo": lopo(models)}
        if n in done:
            row["campaign"] = campaign(models, done[n], run=False)
        elif not args.no_campaign:
            row["campaign"] = campaign(models, args.out / f"campaign-{n}")
        rows.append(row)
        (args.out / "curve.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    head = ["runs per BO kind", *(f"{m} early/missed/Δt" for m in MODEL_NAMES)]
    cells = sorted({k for r in rows for k in r.get("campaign", {})})
    print("| " + " | ".join([*head, *cells]) + " |")
    print("|" + "---|" * (len(head) + len(cells)))
    for r in rows:
        parts = [str(r["n"])]
        for m in MODEL_NAMES:
            t = r["lopo"][m]
            d = "-" if t["delay_median_s"] is None else f"{1e3 * t['delay_median_s']:.0f} ms"
            parts.append(f"{t['early']}/{t['misses']}/{d}")
        parts += [r.get("campaign", {}).get(c, "-") for c in cells]
        print("| " + " | ".join(parts) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
