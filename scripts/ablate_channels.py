"""Which input channels the trained detectors rely on, measured by occlusion.

    python scripts/ablate_channels.py --logs logs/train --models models [--json OUT.json]

For each model, windows are drawn from its labelled training runs as training draws them
(only windows the online detector sees; positives, negatives and hard negatives, see
blendctl.memory.dataset). The model's output on each window is compared with its output when
one group of input features (blendctl.memory.features.GROUPS: position, orientation, twist,
f_ext, joint torques, distance to the goal, E_KE, E_PE and its rate) is replaced by its
training mean -- the model then sees "nothing unusual" in that group. Per group: the mean
|change| of y_hat, and the windows' binary cross-entropy with and without it (a loss that rises
is a group the decision needs). Prints a Markdown table (docs/tactile-memory.md's) and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from blendctl.memory.dataset import Sampling, draw_windows, load_runs, select_runs
from blendctl.memory.features import GROUPS
from blendctl.memory.model import BiLSTMDetector, load_model
from blendctl.vocabulary import MODEL_NAMES

SAMPLING = Sampling(n_far=8, n_near=8, n_hard=8)
"""Windows per segment: as many near the label and hard negatives as elsewhere."""


def _outputs(model: BiLSTMDetector, feats: torch.Tensor, batch: int = 128) -> np.ndarray:
    with torch.inference_mode():
        parts = [model.logits_of_features(feats[i : i + batch]) for i in range(0, len(feats), batch)]
        return torch.sigmoid(torch.cat(parts)).numpy()


def _bce(y_hat: np.ndarray, y: np.ndarray) -> float:
    p = np.clip(y_hat.astype(np.float64), 1e-7, 1 - 1e-7)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def ablate(model: BiLSTMDetector, x: np.ndarray, y: np.ndarray) -> dict[str, dict[str, float]]:
    """Per channel group: mean |delta y_hat| and the loss with the group at its training mean."""
    with torch.inference_mode():
        feats = model.input_features(torch.from_numpy(x))
    base = _outputs(model, feats)
    out = {"(none)": {"mean_abs_change": 0.0, "bce": _bce(base, y)}}
    for group, idx in GROUPS.items():
        occluded = feats.clone()
        occluded[..., list(idx)] = model.input_mean[list(idx)]
        y_g = _outputs(model, occluded)
        out[group] = {"mean_abs_change": float(np.mean(np.abs(y_g - base))), "bce": _bce(y_g, y)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", type=Path, default=Path("logs/train"))
    ap.add_argument("--models", type=Path, default=Path("models"))
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    runs = load_runs(args.logs)
    results: dict[str, dict[str, dict[str, float]]] = {}
    for name in MODEL_NAMES:
        model, side = load_model(args.models / name)
        chosen = select_runs(runs, name, args.seed)
        x, y = draw_windows(chosen, name, np.random.default_rng(args.seed), SAMPLING)
        results[name] = ablate(model, x, y)
        print(f"{name}: {len(x)} windows, transform {side['input_transform']}", file=sys.stderr)
    groups = ["(none)", *GROUPS]
    print("| model | " + " | ".join(groups) + " |")
    print("|---|" + "---|" * len(groups))
    for name, res in results.items():
        cells = [f"{res[g]['bce']:.3f} ({res[g]['mean_abs_change']:.2f})" for g in groups]
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
