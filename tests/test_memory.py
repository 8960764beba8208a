"""Tests of blendctl.memory: the BiLSTM, its files, the training windows, training and the CLI.

The data are small synthetic run logs written with :class:`RunLogWriter`: a touch-recipe run
whose establish-contact BO shows a clear step in f_z at its true end, labelled by a stand-in
labeller that writes ``<log>.labels.json`` from the log's ``true_end`` events (the real labeller
finds the ends in the signals; training reads only the labels file either way).
"""

from __future__ import annotations

import json
import struct
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from safetensors.torch import save_file
from typer.testing import CliRunner

from blendctl.cli import app
from blendctl.errors import ModelError
from blendctl.memory.dataset import (
    LabelledRun,
    Sampling,
    TrainingDataError,
    aftermath_s,
    disturbed_ends,
    draw_windows,
    hard_negatives,
    load_runs,
    replay_ends,
    select_runs,
    window_ends,
)
from blendctl.memory.detector import Detector, MovingAverageTrigger, first_fire
from blendctl.memory.label import LABELLER, NO_EVENT, BOLabel, RunLabels, label_run, write_labels
from blendctl.memory.model import (
    FORMAT_VERSION,
    WINDOW,
    BiLSTMDetector,
    load_model,
    model_paths,
    n_parameters,
    save_model,
)
from blendctl.memory.train import (
    SECONDS_PER_WINDOW_PASS,
    ReplayTotals,
    TrainConfig,
    detector_metrics,
    feature_stats,
    summarise_rows,
    train_model,
)
from blendctl.recipe import load_recipe, models_dir, recipes_dir
from blendctl.runlog import RunLogWriter, read_run

TOUCH_TEXT = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
FZ = 14
"""Column of f_ext z in the PQM vector (blendctl.control.pqm.PQM_NAMES)."""


# --- synthetic labelled logs -----------------------------------------------------------------


def _touch_bo_events(log: RunLogWriter, k: int, t_s: float) -> None:
    """A synthetic touch run's BO events at step ``k``: move-to-pose ends at 1.0 s and establish
    contact blends in until 1.5 s."""
    if k == 1000:
        log.event(t_s, "bo_end", index=0, bo="move_to_pose")
        log.event(t_s, "blend_start", src=0, dst=1)
    if k == 1500:
        log.event(t_s, "blend_end", bo="establish_contact")


def _write_log(path: Path, seed: int, *, true_end_s: float, position: str = "T1", n: int = 2500) -> Path:
    """A touch run: move-to-pose [0, 1.0) s, establish contact [1.0, end] s (blended in until
    1.5 s), f_z steps up at ``true_end_s`` (plus noise), the BO ends 0.4 s later (the delayed
    oracle's hold)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    pqm = rng.normal(0.0, 0.3, size=(n, 32)).astype(np.float32)
    pqm[:, FZ] += np.where(t >= true_end_s, 5.0, 0.0)
    end_s = min(true_end_s + 0.4, t[-1] - 0.1)
    meta = {"process": "touch", "position": position, "method": "delayed_oracle", "seed": str(seed)}
    meta["recipe_yaml"] = TOUCH_TEXT
    with RunLogWriter(path, meta, {"pqm": 32}) as log:
        log.event(0.0, "bo_start", index=0, bo="move_to_pose")
        for k in range(n):
            _touch_bo_events(log, k, float(t[k]))
            if abs(t[k] - true_end_s) < 5e-4:
                log.event(t[k], "true_end", index=1, bo="establish_contact")
            log.step(float(t[k]), pqm[k])
        log.event(end_s, "bo_end", index=1, bo="establish_contact")
        log.close("success", "synthetic")
    return path


def _standin_label(log: Path) -> Path:
    """Labels file in :mod:`blendctl.memory.label`'s format, its labels taken from the log's
    ``true_end`` events (the synthetic signals are not what the real labeller is tuned for)."""
    run = read_run(log)
    ev = run.events
    start = {0: 0.0, **{e["dst"]: e["t_s"] for e in ev if e["kind"] == "blend_start"}}
    end = {e["index"]: e["t_s"] for e in ev if e["kind"] == "bo_end"}
    true = {e["index"]: e["t_s"] for e in ev if e["kind"] == "true_end"}
    bos = tuple(
        BOLabel(
            index=i,
            kind="establish_contact",
            model="establish_contact",
            segment_start_s=start[i],
            segment_end_s=end[i],
            search_start_s=start[i],
            label_s=true[i],
            method="test",
            channels=(),
            true_end_s=true[i],
        )
        for i in true
    )
    meta = run.metadata
    labels = RunLabels(
        log=log.name, process=meta["process"], position=meta["position"], seed=meta["seed"], bos=bos
    )
    return write_labels(log, labels)


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five labelled synthetic runs (true ends 1.6-2.0 s) at three training positions, and one
    unlabelled."""
    folder = tmp_path_factory.mktemp("memlogs")
    for i in range(5):
        pos = f"T{1 + i % 3}"
        log = folder / f"touch-T1-{1000 + i}.mcap"
        _standin_label(_write_log(log, 1000 + i, true_end_s=1.6 + 0.1 * i, position=pos))
    _write_log(folder / "touch-T2-1100.mcap", 1100, true_end_s=1.7)
    return folder


@pytest.fixture(scope="module")
def runs(log_dir: Path) -> list[LabelledRun]:
    return load_runs(log_dir)


def _tiny_config(seed: int = 0, epochs: int = 3) -> TrainConfig:
    return TrainConfig(
        seed=seed, budget_s=1e6, max_epochs=epochs, sampling=Sampling(4, 4, 2), workers=1, eval_every=1
    )


# --- model and files -------------------------------------------------------------------------


def test_model_size_and_output_shape() -> None:
    torch.manual_seed(0)
    model = BiLSTMDetector().eval()
    # 2 directions x [4*64*(32+64) + 8*64] + 2 x [4*64*(128+64) + 8*64] + 129 readout
    assert n_parameters(model) == 149_633
    y = model(torch.randn(3, WINDOW, 32))
    assert y.shape == (3,)
    assert bool(((y > 0) & (y < 1)).all())


def test_standardisation_uses_stored_statistics() -> None:
    torch.manual_seed(0)
    model = BiLSTMDetector(transform="absolute").eval()  # the statistics are of the features
    x = torch.randn(2, 50, 32)
    mean, std = torch.linspace(-3, 3, 32), torch.linspace(0.5, 4, 32)
    y0 = model(x)
    model.set_input_stats(mean, std)
    assert torch.allclose(model(x * std + mean), y0, atol=1e-6)


def _saved(tmp_path: Path, name: str = "establish_contact") -> tuple[BiLSTMDetector, Path]:
    torch.manual_seed(1)
    model = BiLSTMDetector()
    model.set_input_stats(torch.randn(32), torch.rand(32) + 0.5)
    save_model(tmp_path / name, model, {"model": name, "validation": {"loss": 0.1}})
    return model.eval(), tmp_path / name


def test_save_load_round_trip_identical(tmp_path: Path) -> None:
    model, path = _saved(tmp_path)
    loaded, side = load_model(path.with_suffix(".safetensors"), kind="establish_contact")
    x = torch.randn(4, WINDOW, 32)
    with torch.inference_mode():
        assert torch.equal(model(x), loaded(x))
    assert side["format_version"] == FORMAT_VERSION
    assert side["kinds"] == ["establish_contact"] and side["window"] == WINDOW and side["input_size"] == 32
    assert side["validation"] == {"loss": 0.1} and len(side["input_std"]) == 32 and side["code_version"]
    # screw_driving decides BOs of kind screw
    save_model(tmp_path / "screw_driving", model, {"model": "screw_driving"})
    assert load_model(tmp_path / "screw_driving.json", kind="screw")[1]["kinds"] == ["screw"]


def _edit_sidecar(path: Path, **changes: Any) -> None:
    side_path = model_paths(path)[1]
    side = json.loads(side_path.read_text())
    side.update(changes)
    side_path.write_text(json.dumps(side))


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"window": 400}, "window"),
        ({"input_size": 31}, "input_size"),
        ({"format_version": 1}, "format_version"),
        ({"input_transform": "polar"}, "input_transform"),
        ({"model": "plug"}, "plug"),
        ({"kinds": ["find_hole"]}, "kinds"),
        ({"input_std": [1.0] * 31}, "input_std"),
    ],
)
def test_load_refuses_mismatched_sidecar(tmp_path: Path, change: dict[str, Any], needle: str) -> None:
    _, path = _saved(tmp_path)
    _edit_sidecar(path, **change)
    with pytest.raises(ModelError, match=needle) as info:
        load_model(path)
    assert "establish_contact.json" in str(info.value) or "establish_contact.safetensors" in str(info.value)


def test_load_refuses_wrong_kind(tmp_path: Path) -> None:
    _, path = _saved(tmp_path)
    with pytest.raises(ModelError, match=r"establish_contact\.json.*'screw_driving' model"):
        load_model(path, kind="screw")


def test_load_refuses_truncated_and_garbage_weights(tmp_path: Path) -> None:
    _, path = _saved(tmp_path)
    weights = model_paths(path)[0]
    blob = weights.read_bytes()
    weights.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ModelError, match=r"establish_contact\.safetensors.*truncated or corrupt"):
        load_model(path)
    weights.write_bytes(b"\x80\x04garbage, maybe a pickle" * 10)
    with pytest.raises(ModelError, match=r"establish_contact\.safetensors"):
        load_model(path)
    model_paths(path)[1].write_text("{not json")
    with pytest.raises(ModelError, match=r"establish_contact\.json.*not valid JSON"):
        load_model(path)


def test_load_refuses_missing_and_misshapen_tensors(tmp_path: Path) -> None:
    model, path = _saved(tmp_path)
    weights = model_paths(path)[0]
    state = {k: v.clone() for k, v in model.state_dict().items()}
    meta = {"format_version": str(FORMAT_VERSION), "model": "establish_contact"}
    save_file({k: v for k, v in state.items() if k != "readout.bias"}, str(weights), metadata=meta)
    with pytest.raises(ModelError, match=r"missing readout\.bias"):
        load_model(path)
    save_file({**state, "readout.weight": torch.zeros(1, 64)}, str(weights), metadata=meta)
    with pytest.raises(ModelError, match=r"readout\.weight.*\(1, 64\).*\(1, 128\)"):
        load_model(path)
    save_file(state, str(weights), metadata={**meta, "model": "insert"})
    with pytest.raises(ModelError, match="'insert'"):
        load_model(path)
    weights.unlink()
    with pytest.raises(ModelError, match="not found"):
        load_model(path)


def test_safetensors_header_is_plain_json(tmp_path: Path) -> None:
    """The weights file is a safetensors file (8-byte length + JSON header), never a pickle."""
    _, path = _saved(tmp_path)
    blob = model_paths(path)[0].read_bytes()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8 : 8 + n])
    assert header["__metadata__"]["model"] == "establish_contact"
    assert "lstm.weight_ih_l0" in header and "input_mean" in header


# --- dataset ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_load_runs_skips_unlabelled_and_reads_labels(log_dir: Path) -> None:
    notes: list[str] = []
    runs = load_runs(log_dir, notes.append)
    assert sorted(r.name for r in runs) == [f"touch-T1-{1000 + i}.mcap" for i in range(5)]
    assert any("touch-T2-1100.mcap" in n and "no labels file" in n for n in notes)
    seg = runs[0].segments_for("establish_contact")[0]
    assert (seg.start, seg.current, seg.label) == (1000, 1501, 1600)
    assert (seg.threshold, seg.moving_average) == (0.90, 2)  # Table II, from the log's recipe
    assert (
        runs[0].detector_every_n_steps
        == load_recipe(recipes_dir() / "touch.yaml").simulation.detector_every_n_steps
    )


def test_load_runs_refuses_evaluation_position_and_empty(tmp_path: Path) -> None:
    _standin_label(_write_log(tmp_path / "touch-A-1000.mcap", 1000, true_end_s=1.6, position="A"))
    notes: list[str] = []
    with pytest.raises(TrainingDataError, match="no usable labelled run"):
        load_runs(tmp_path, notes.append)
    assert any("evaluation position A" in n for n in notes)
    with pytest.raises(TrainingDataError, match="no usable labelled run"):
        load_runs(_empty(tmp_path))


def _empty(tmp_path: Path) -> Path:
    folder = tmp_path / "empty"
    folder.mkdir(exist_ok=True)
    return folder


@pytest.mark.slow
def test_select_runs_caps_the_count(runs: list[LabelledRun]) -> None:
    assert len(select_runs(runs, "establish_contact", seed=0, max_runs=3)) == 3
    assert select_runs(runs, "establish_contact", 0, 3) == select_runs(runs, "establish_contact", 0, 3)
    assert select_runs(runs, "plug", seed=0) == []


@pytest.mark.slow
def test_windows_are_labelled_at_the_label(runs: list[LabelledRun]) -> None:
    run = runs[0]
    seg = run.segments_for("establish_contact")[0]
    counts: dict[str, int] = {}
    x, y = draw_windows(
        [run], "establish_contact", np.random.default_rng(0), Sampling(16, 16, 0, 0.1), counts
    )
    assert x.shape == (32, WINDOW, 32) and y.shape == (32,)
    # windows reach back before the segment start; the label follows the window's last sample;
    # no window ends in the blend in (before the BO is current): the online detector never sees those
    for window, label in zip(x, y, strict=True):
        j = int(np.flatnonzero((run.pqm == window[-1]).all(axis=1))[0])
        assert seg.current <= j <= seg.end
        np.testing.assert_array_equal(window, run.pqm[j - WINDOW + 1 : j + 1])
        assert label == float(j >= seg.label)
    assert 0 < y.mean() < 1
    assert counts["positive"] == int(y.sum()) and sum(counts.values()) == len(y)
    # before the run's first sample the history is that sample repeated
    w = run.windows(np.array([3]))[0]
    np.testing.assert_array_equal(w[: WINDOW - 4], np.repeat(run.pqm[:1], WINDOW - 4, axis=0))
    np.testing.assert_array_equal(w[-4:], run.pqm[:4])


def _with(run: LabelledRun, **changes: Any) -> LabelledRun:
    fields = {k: v for k, v in run.__dict__.items() if k != "_padded"}
    return LabelledRun(**{**fields, **changes})


@pytest.mark.slow
def test_hard_negatives_are_pressed_and_still_or_at_the_edge(runs: list[LabelledRun]) -> None:
    run = max(runs, key=lambda r: r.segments[0].label)  # current 1.5 s, label 2.0 s
    seg = run.segments_for("establish_contact")[0]
    pqm = run.pqm.copy()
    pqm[:, 6:9] = 0.01  # moving at 17 mm/s everywhere ...
    pqm[seg.current + 10 : seg.current + 160, 6:9] = 0.0  # ... except 150 ms standing still
    pqm[seg.current : seg.label, 12:15] = 2.0  # pressed
    still_run = _with(run, pqm=pqm)
    still, edge = hard_negatives(still_run, seg, 0.1, 1e-3)
    # still: the 100 ms mean speed is below 2 mm/s only where (nearly) all the span stood still
    # (at most 11 of its 100 samples moving at 17 mm/s)
    assert len(still) > 40 and np.all((still >= seg.current + 98) & (still < seg.current + 172))
    assert len(edge) == 100 and np.all((edge >= seg.label - 100) & (edge < seg.label))
    counts: dict[str, int] = {}
    draw_windows([still_run], "establish_contact", np.random.default_rng(1), Sampling(0, 0, 20, 0.1), counts)
    assert counts["hard_negative_still"] + counts["hard_negative_edge"] == 20


@pytest.mark.slow
def test_segment_done_on_arrival_gives_positives_only(runs: list[LabelledRun]) -> None:
    run = runs[0]
    seg = run.segments_for("establish_contact")[0]
    arrived = type(seg)(**{**seg.__dict__, "label": seg.start, "on_arrival": True})
    counts: dict[str, int] = {}
    rng = np.random.default_rng(2)
    pqm = run.pqm.copy()
    pqm[:, 27] = -0.003  # the tip 3 mm below the believed goal: in the mouth
    deep = _with(run, pqm=pqm, segments=(arrived,))
    _, y = draw_windows([deep], "establish_contact", rng, Sampling(8, 8, 8), counts)
    assert len(y) == 16 and np.all(y == 1) and counts["positive_on_arrival"] == 16


@pytest.mark.slow
def test_feature_stats_are_of_the_transformed_windows(runs: list[LabelledRun]) -> None:
    x, _ = draw_windows(runs[:2], "establish_contact", np.random.default_rng(0), Sampling(4, 4, 0))
    model = BiLSTMDetector()
    mean, std = feature_stats(model, x)
    with torch.inference_mode():
        f = model.input_features(torch.from_numpy(x)).double().numpy()
    assert np.all(f[:, 0, 18:25] == 0)  # joint torques relative to the window's start
    flat = f.reshape(-1, 32)
    np.testing.assert_allclose(mean, flat.mean(axis=0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(std, flat.std(axis=0), rtol=1e-3, atol=1e-6)


@pytest.mark.slow
def test_feature_stats_of_a_stride_model_are_of_its_decimated_windows(runs: list[LabelledRun]) -> None:
    x, _ = draw_windows(runs[:2], "establish_contact", np.random.default_rng(0), Sampling(4, 4, 0))
    model = BiLSTMDetector(stride=5)
    mean, std = feature_stats(model, x)
    with torch.inference_mode():
        f = model.input_features(torch.from_numpy(x)).double().numpy()
    assert f.shape[1] == WINDOW // 5
    np.testing.assert_array_equal(f, BiLSTMDetector().input_features(torch.from_numpy(x[:, 4::5])).numpy())
    flat = f.reshape(-1, 32)
    np.testing.assert_allclose(mean, flat.mean(axis=0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(std, flat.std(axis=0), rtol=1e-3, atol=1e-6)


@pytest.mark.slow
def test_replay_runs_every_n_steps(runs: list[LabelledRun]) -> None:
    seg = runs[0].segments_for("establish_contact")[0]
    ends = replay_ends(seg, 10)
    assert ends[0] == seg.current + 9 and np.all(np.diff(ends) == 10) and ends[-1] <= seg.end


# --- detector rule ---------------------------------------------------------------------------


def test_moving_average_rule_online_and_replayed() -> None:
    y = np.array([0.95, 0.2, 0.9, 0.95, 0.99, 0.99])
    assert first_fire(y, 0.9, 1) == 0
    assert first_fire(y, 0.9, 2) == 3  # (0.9 + 0.95) / 2 = 0.925
    assert first_fire(y, 0.97, 3) == 5  # (0.95 + 0.99 + 0.99) / 3 = 0.977
    assert first_fire(y, 0.98, 3) is None
    assert first_fire(y[:1], 0.5, 2) is None  # fewer than k outputs cannot fire
    for k, delta in ((1, 0.9), (2, 0.9), (3, 0.97), (3, 0.98), (8, 0.5)):
        trig = MovingAverageTrigger(delta, k)
        fired = next((i for i, v in enumerate(y) if trig.update(v)), None)
        assert fired == first_fire(y, delta, k)


# --- training --------------------------------------------------------------------------------


@pytest.mark.slow
def test_tiny_training_lowers_the_loss_and_is_deterministic(runs: list[LabelledRun]) -> None:
    a = train_model("establish_contact", runs, _tiny_config(seed=5, epochs=3))
    b = train_model("establish_contact", runs, _tiny_config(seed=5, epochs=3))
    final = [h for h in a.history if h.job == "all"]
    assert final[-1].train_loss < final[0].train_loss
    assert [h.val_loss for h in a.history] == [h.val_loss for h in b.history]
    for key, value in a.model.state_dict().items():
        assert torch.equal(value, b.model.state_dict()[key]), key
    side = a.sidecar
    assert side["training_data"]["split"] == "leave one training position out"
    assert side["training_data"]["positions"] == ["T1", "T2", "T3"]
    assert side["training_data"]["label_source"] == [LABELLER]
    # one fold per training position; each replays the runs at the position it did not train at
    folds = side["lopo"]["folds"]
    assert [f["held_out"] for f in folds] == ["T1", "T2", "T3"]
    assert [f["runs_held_out"] for f in folds] == [2, 2, 1]
    assert all(f["runs_train"] + f["runs_held_out"] == 5 for f in folds)
    det = side["detector"]
    assert det["n_segments"] == 5 and det["fired"] + det["misses"] == 5
    assert {r["position"] for r in det["segments"]} == {"T1", "T2", "T3"}
    assert {"delay_median_s", "delay_p95_s", "early"} <= set(det)
    tr = side["training"]
    assert tr["epochs_run"] == 3 and 2 <= tr["chosen_epoch"] <= 3 and tr["threads"] >= 1
    assert set(tr["curves"]) == {"T1", "T2", "T3", "all"}


@pytest.mark.slow
def test_training_in_worker_processes_gives_the_same_model(runs: list[LabelledRun]) -> None:
    one = train_model("establish_contact", runs, _tiny_config(seed=2, epochs=2))
    two = train_model("establish_contact", runs, replace(_tiny_config(seed=2, epochs=2), workers=2))
    for key, value in one.model.state_dict().items():
        assert torch.equal(value, two.model.state_dict()[key]), key
    assert one.sidecar["lopo"] == two.sidecar["lopo"]


@pytest.mark.slow
def test_detector_metrics_count_early_fires_and_misses(runs: list[LabelledRun]) -> None:
    class Constant(BiLSTMDetector):
        def __init__(self, value: float) -> None:
            super().__init__()
            self.value = value

        def forward(self, windows: torch.Tensor) -> torch.Tensor:
            return torch.full((windows.shape[0],), self.value)

    always = detector_metrics(Constant(0.99), runs, "establish_contact")
    assert always["before_true_end"] == always["fired"] == len(runs) and always["misses"] == 0
    assert always["delay_median_s"] < 0
    # early: a premature transition by the referee's rule, the true end more than 0.25 s later
    delays = [row["delay_s"] for row in always["segments"]]
    assert always["early"] == sum(d < -0.25 for d in delays) and 0 < always["early"] < len(runs)
    assert always["earliest_s"] == min(delays)
    never = detector_metrics(Constant(0.01), runs, "establish_contact")
    assert never["misses"] == len(runs) and never["delay_median_s"] is None


@pytest.mark.slow
def test_detector_predicts_like_the_model(tmp_path: Path, runs: list[LabelledRun]) -> None:
    model, path = _saved(tmp_path)
    det = Detector(path, kind="establish_contact")
    window = runs[0].windows(np.array([1700]))[0]
    with torch.inference_mode():
        want = float(model(torch.from_numpy(window)[None])[0])
    assert det.predict(window.astype(np.float64)) == pytest.approx(want, abs=1e-7)
    np.testing.assert_array_equal(det.input_mean, model.input_mean.numpy())
    with pytest.raises(ModelError, match="shape"):
        det.predict(window[:100])
    with pytest.raises(ModelError):
        Detector(path, kind="plug")


@pytest.mark.slow
def test_train_refuses_an_empty_training_set(runs: list[LabelledRun]) -> None:
    with pytest.raises(TrainingDataError, match="find_hole"):
        train_model("find_hole", runs, _tiny_config())
    with pytest.raises(TrainingDataError, match="two or more"):
        train_model("establish_contact", [r for r in runs if r.position == "T1"], _tiny_config())


# --- CLI -------------------------------------------------------------------------------------


def test_cli_train_on_empty_folder_exits_2(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["train", "--logs", str(_empty(tmp_path)), "--out", str(tmp_path / "m")])
    assert result.exit_code == 2, result.output
    assert "no usable labelled run" in result.output and "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    result = CliRunner().invoke(app, ["train", "nonsense", "--logs", str(tmp_path)])
    assert result.exit_code == 2 and "unknown model" in result.output


@pytest.mark.slow
def test_cli_train_writes_models(log_dir: Path, tmp_path: Path) -> None:
    # a named model without enough runs is bad input
    result = CliRunner().invoke(app, ["train", "plug", "--logs", str(log_dir), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "plug (0)" in result.output
    # a 1 s budget allows an epoch of 8 windows per segment: seconds
    args = ["train", "establish_contact", "--logs", str(log_dir), "--out", str(tmp_path), "--budget-s", "1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "no labels file" in result.output and "trained detectors" in result.output
    _, side = load_model(tmp_path / "establish_contact", kind="establish_contact")
    assert (
        side["training"]["epochs_run"] >= 1 and side["detector"]["n_segments"] == 5
    )  # every run held out once


@pytest.mark.slow
def test_cli_train_stride(log_dir: Path, tmp_path: Path) -> None:
    base = ["train", "establish_contact", "--logs", str(log_dir), "--out", str(tmp_path), "--budget-s", "1"]
    for bad in ("3", "0", "500"):
        result = CliRunner().invoke(app, [*base, "--stride", bad])
        assert result.exit_code == 2 and "--stride" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "establish_contact.json").exists()
    result = CliRunner().invoke(app, [*base, "--stride", "5"])
    assert result.exit_code == 0, result.output
    model, side = load_model(tmp_path / "establish_contact", kind="establish_contact")
    assert model.stride == side["stride"] == 5 and side["detector"]["n_segments"] == 5
    assert side["training"]["seconds_per_window_pass"] == pytest.approx(SECONDS_PER_WINDOW_PASS / 5)


def test_goal_augmentation_moves_only_the_goal_within_the_tolerances() -> None:
    from blendctl.memory.dataset import augment_goal

    rng = np.random.default_rng(4)
    w = rng.normal(0.0, 1e-3, size=(64, WINDOW, 32)).astype(np.float32)
    w[..., 27] = -0.002  # 2 mm below the believed goal
    w[..., 30] = 0.3 * 9.81 * w[..., 27]  # E_PE of a 0.3 kg tool
    out = augment_goal(w, (0.0025, 0.001), rng)
    shift = (out[..., 25:28] - w[..., 25:28]).astype(np.float64)
    # one constant offset per window, inside the disc and the height band
    assert np.allclose(shift, shift[:, :1], atol=1e-7)
    assert np.all(np.hypot(shift[:, 0, 0], shift[:, 0, 1]) <= 0.0025 + 1e-7)
    assert np.all(np.abs(shift[:, 0, 2]) <= 0.001 + 1e-7) and np.ptp(shift[:, 0, 2]) > 1e-3
    np.testing.assert_allclose(out[..., 28], np.linalg.norm(out[..., 25:28], axis=-1), rtol=1e-5)
    np.testing.assert_allclose(out[..., 30], 0.3 * 9.81 * out[..., 27], rtol=1e-4, atol=1e-8)
    untouched = [i for i in range(32) if i not in (25, 26, 27, 28, 30)]
    np.testing.assert_array_equal(out[..., untouched], w[..., untouched])
    assert augment_goal(w, (0.0, 0.0), rng) is w


@pytest.mark.slow
def test_a_shallow_arrival_teaches_nothing(runs: list[LabelledRun]) -> None:
    from blendctl.memory.dataset import SHALLOW_ARRIVAL, teaches

    run = runs[0]
    seg = run.segments_for("establish_contact")[0]
    arrived = type(seg)(**{**seg.__dict__, "label": seg.start, "on_arrival": True})
    for depth_m, kept in ((0.0005, False), (0.0015, False), (0.003, True)):
        pqm = run.pqm.copy()
        pqm[:, 27] = -depth_m  # the tip this far below the believed goal
        deep = _with(run, pqm=pqm, segments=(arrived,), goal_uncertainty_m=(0.0025, 0.001))
        assert teaches(deep, arrived) is kept
        counts: dict[str, int] = {}
        _, y = draw_windows([deep], "establish_contact", np.random.default_rng(0), Sampling(4, 4, 0), counts)
        assert (len(y) == 8) is kept and counts.get(SHALLOW_ARRIVAL, 0) == (not kept)
    assert teaches(run, seg)  # a segment with its event in it always teaches


@pytest.mark.slow
def test_a_disturbance_before_the_event_gives_hard_negatives(runs: list[LabelledRun]) -> None:
    """Windows ending in a push well before the label are hard negatives (half the hard ones);
    a push the label lies in gives no window at all (the event may have come with it)."""
    run = max(runs, key=lambda r: r.segments[0].label)  # current 1.5 s, label 2.0 s
    seg = run.segments_for("establish_contact")[0]
    early = _with(run, disturbed=((seg.current + 20, seg.current + 150),))
    counts: dict[str, int] = {}
    rng = np.random.default_rng(3)
    sampling = Sampling(8, 8, 20, 0.1)
    _x, y = draw_windows([early], "establish_contact", rng, sampling, counts)
    assert counts["hard_negative_disturbed"] >= 10
    # disturbed before its label: negatives only, none within near_s of the label
    assert counts["disturbed_negatives_only"] == 1 and len(y) and not y.any()
    # disturbed only after its event: positives as in any segment
    late = _with(run, disturbed=((seg.label + 120, seg.label + 150),))
    _x, y = draw_windows([late], "establish_contact", np.random.default_rng(3), sampling)
    assert y.any() and not y.all()
    pushed, ambiguous = disturbed_ends(early, seg, sampling.near_s, early.dt_s)
    after = round(aftermath_s("establish_contact") / early.dt_s)  # the windows reach past its end
    assert len(pushed) == 131 + after and len(ambiguous) == 0
    assert np.all(pushed < seg.label - 100)
    # the label inside the disturbance: nothing drawn from it
    around = _with(run, disturbed=((seg.label - 50, seg.label + 50),))
    pushed, ambiguous = disturbed_ends(around, seg, sampling.near_s, around.dt_s)
    assert len(pushed) == 0 and len(ambiguous) == min(101 + after, seg.end - seg.label + 51)
    ends, _kinds = window_ends(around, seg, np.random.default_rng(4), sampling, around.dt_s)
    assert not np.any(ends >= seg.label - 50)
    # an undisturbed run draws exactly what it drew before disturbed runs existed
    a = window_ends(run, seg, np.random.default_rng(5), sampling, run.dt_s)
    b = window_ends(_with(run, disturbed=()), seg, np.random.default_rng(5), sampling, run.dt_s)
    np.testing.assert_array_equal(a[0], b[0])


@pytest.mark.slow
def test_disturbed_runs_are_chosen_beside_the_undisturbed_ones(runs: list[LabelledRun]) -> None:
    pushed = [_with(r, path=r.path.with_name("d-" + r.path.name), disturbed=((10, 20),)) for r in runs]
    chosen = select_runs([*runs, *pushed], "establish_contact", seed=0, max_runs=3)
    assert sum(r.is_disturbed for r in chosen) == 3 and sum(not r.is_disturbed for r in chosen) == 3


@pytest.mark.slow
def test_the_replay_is_split_into_undisturbed_and_disturbed_runs(runs: list[LabelledRun]) -> None:
    torch.manual_seed(0)
    model = BiLSTMDetector()
    pushed = [_with(runs[0], path=runs[0].path.with_name("d.mcap"), disturbed=((10, 20),))]
    totals = ReplayTotals.from_json(detector_metrics(model, [*runs, *pushed], "establish_contact"))
    clean, disturbed = totals.part(False), totals.part(True)
    assert clean.n_segments == len(runs) and disturbed.n_segments == 1
    assert clean.early + disturbed.early == totals.early and clean.misses + disturbed.misses == totals.misses


# --- failed disturbed attempts -----------------------------------------------------------------


def _write_failed_log(path: Path, seed: int, *, disturbed: bool, n: int = 2500) -> Path:
    """A touch run whose establish contact never ends (the tool pushed off the plate: f_z stays
    at noise) and times out at the log's end; pushed 0.2 s into it when ``disturbed``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    pqm = rng.normal(0.0, 0.3, size=(n, 32)).astype(np.float32)
    meta = {"process": "touch", "position": "T2", "method": "delayed_oracle", "seed": str(seed)}
    meta["recipe_yaml"] = TOUCH_TEXT
    with RunLogWriter(path, meta, {"pqm": 32}) as log:
        log.event(0.0, "bo_start", index=0, bo="move_to_pose")
        for k in range(n):
            _touch_bo_events(log, k, float(t[k]))
            if disturbed and k == 1700:
                log.event(t[k], "disturbance", what="push", index=0, during="establish_contact")
            if disturbed and k == 1850:
                log.event(t[k], "disturbance_end", what="push", index=0)
            log.step(float(t[k]), pqm[k])
        log.close("failure", "bo_timeout", detail="BO 1 (establish_contact) did not end within 1.5 s")
    return path


def test_a_failed_disturbed_attempt_teaches_its_failed_bo_as_negatives_only(tmp_path: Path) -> None:
    """The labeller marks the BO a failed run failed in as ``no_event``; the training takes a
    disturbed such run beside the capped sets, with negatives only; an undisturbed failure is left
    out; the replay counts any fire in it as early and none as no miss."""
    folder = tmp_path / "logs"
    folder.mkdir()
    for i in range(3):
        _standin_label(_write_log(folder / f"ok-{i}.mcap", 1000 + i, true_end_s=1.7, position=f"T{i + 1}"))
    failed = _write_failed_log(folder / "failed-pushed.mcap", 2000, disturbed=True)
    undisturbed = _write_failed_log(folder / "failed-plain.mcap", 2001, disturbed=False)
    for log in (failed, undisturbed):
        (bo,) = label_run(read_run(log)).bos
        assert (bo.kind, bo.method) == ("establish_contact", NO_EVENT)
        assert bo.label_s == bo.segment_end_s == pytest.approx(2.499)  # the run's end
        write_labels(log, label_run(read_run(log)))
    notes: list[str] = []
    runs = load_runs(folder, notes.append)
    assert any("failed-plain" in n and "undisturbed failed run" in n for n in notes)
    (pushed,) = [r for r in runs if r.failed]
    (seg,) = pushed.segments
    assert pushed.is_disturbed and seg.no_event and seg.label == seg.end + 1
    # chosen beside the capped sets: one undisturbed run at most, and the failed one on top
    chosen = select_runs(runs, "establish_contact", seed=0, max_runs=1)
    assert [r.failed for r in chosen].count(True) == 1 and len(chosen) == 2
    import blendctl.memory.dataset as dataset

    left_out = dataset.FAILED_ATTEMPTS_LEFT_OUT | {"establish_contact"}
    with pytest.MonkeyPatch.context() as mp:  # a model that trains without them (find_hole)
        mp.setattr(dataset, "FAILED_ATTEMPTS_LEFT_OUT", left_out)
        assert not [r for r in select_runs(runs, "establish_contact", seed=0, max_runs=1) if r.failed]
    # negatives only: every window a 0, whatever the sampling
    counts: dict[str, int] = {}
    _x, y = draw_windows(
        [pushed], "establish_contact", np.random.default_rng(0), Sampling(8, 8, 8, 0.1), counts
    )
    assert len(y) and not y.any()
    # the replay: a fire there is early, no fire is no miss
    rows = [
        {"disturbed": True, "no_event": True, "fire_s": f, "delay_s": None, "reference": NO_EVENT}
        for f in (2.0, None)
    ]
    totals = summarise_rows(rows)
    assert (totals["early"], totals["misses"], totals["fired"], totals["no_event"]) == (1, 0, 1, 2)


@pytest.mark.parametrize("kind", ["find_socket", "plug"])
@pytest.mark.parametrize("off_m", [0.005, 0.02])
def test_a_detector_ends_its_bo_only_within_the_processs_reach(off_m: float, kind: str) -> None:
    """usb's find_socket and plug with the shipped models and a threshold they always pass: within
    the search's 9.5 mm reach of the believed goal each ends its BO, 20 mm off (a plug pushed down
    the housing's flank) neither does."""
    from states import make_state

    from blendctl.switching.base import SwitchInput
    from blendctl.switching.learned import LearnedPolicy
    from blendctl.vocabulary import EndCause

    recipe = load_recipe(recipes_dir() / "usb.yaml")
    index = [bo.kind for bo in recipe.bos].index(kind)
    bo = recipe.bos[index]
    assert bo.termination.learned is not None
    learned = bo.termination.learned.model_copy(update={"threshold": 1e-9, "moving_average": 1})
    bo = bo.model_copy(update={"termination": bo.termination.model_copy(update={"learned": learned})})
    recipe = recipe.model_copy(update={"bos": [*recipe.bos[:index], bo, *recipe.bos[index + 1 :]]})
    policy = LearnedPolicy.for_recipe(recipe, models_dir())
    policy._pipelined = False  # the answer at the tick it is asked, not the next
    try:
        policy.bo_started(index, bo)
        state = make_state()
        goal = state.position.copy()
        goal[0] -= off_m
        inp = SwitchInput(bo, 1.0, state, np.zeros(32), goal, np.eye(3))
        ends = []
        for _ in range(WINDOW + 2 * recipe.simulation.detector_every_n_steps):
            policy.observe(np.zeros(32))
            ends.append(policy.done(inp, state.position))
        assert policy.detector_output()[1] > 1e-9  # the detector's mean passed the threshold
        assert (EndCause.DETECTOR in ends) == (off_m < 0.0095)
    finally:
        policy.close()
