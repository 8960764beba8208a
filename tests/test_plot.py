"""Per-run plots (paper Fig. 4 / Fig. 5): real touch runs drawn to PNG, truncated logs, bad input."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from blendctl.errors import BlendctlError, LogError
from blendctl.executor import run_trial
from blendctl.experiments.plot import decimate, figure_size_px, plot_run, run_title
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.runlog import read_run

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def touch_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One touch run at A, seed 1, per method: learned has a detector, the baseline has none."""
    path = recipes_dir() / "touch.yaml"
    recipe, text = load_recipe(path), path.read_text(encoding="utf-8")
    folder = tmp_path_factory.mktemp("plot_logs")
    logs = {}
    for method in ("learned", "baseline"):
        result = run_trial(recipe, text, "A", method, 1, folder / f"touch-{method}.mcap")
        assert result.success, result.detail
        logs[method] = Path(result.log)
    return logs


def _assert_png(path: Path, n_panels: int) -> None:
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 50_000  # panels of lines and marks, not a blank canvas
    image = mpimg.imread(path)
    width, height = figure_size_px(n_panels)
    assert image.shape[:2] == (height, width)
    assert image[..., :3].std() > 0.05  # something is drawn


@pytest.mark.parametrize(("method", "n_panels"), [("learned", 5), ("baseline", 4)])
def test_plot_run_draws_weights_energies_tank_and_the_detector_of_a_touch_run(
    method: str, n_panels: int, touch_logs: dict[str, Path], tmp_path: Path
) -> None:
    # Learned switching adds the detector panel (e); the baseline's detector column is all NaN.
    out = tmp_path / "new" / "folder" / "run.png"
    assert plot_run(touch_logs[method], out, max_points=1000) == out  # the folder is created
    _assert_png(out, n_panels)
    assert run_title(read_run(touch_logs[method])).startswith(
        f"touch at A, {method} switching, seed 1 - success"
    )


def test_truncated_log_still_plots_and_says_so(touch_logs: dict[str, Path], tmp_path: Path) -> None:
    data = touch_logs["learned"].read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: len(data) // 2])
    run = read_run(cut, allow_truncated=True)
    assert run.truncated and run.outcome is None and run.n_steps > 0
    assert "TRUNCATED" in run_title(run)
    # Half the touch run is move-to-pose only: no detector output yet, so four panels. A path is
    # read with allow_truncated=True.
    _assert_png(plot_run(cut, tmp_path / "killed.png"), 4)


def test_bad_input_raises_blendctl_errors(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a run log\n", encoding="utf-8")
    with pytest.raises(LogError, match="not an MCAP file"):
        plot_run(bad, tmp_path / "bad.png")
    with pytest.raises(LogError, match="not found"):
        plot_run(tmp_path / "missing.mcap", tmp_path / "bad.png")
    with pytest.raises(BlendctlError, match="max_points"):
        plot_run(bad, tmp_path / "bad.png", max_points=10)
    assert not (tmp_path / "bad.png").exists()


def test_decimate_keeps_extremes_time_order_and_gaps() -> None:
    n = 10_001
    t = np.arange(n) * 1e-3
    y = np.sin(t)
    y[1234] = 50.0  # a one-sample spike (a contact onset) must survive
    y[7000:7010] = np.nan  # a gap (no detector output), shorter than a bucket, must stay a gap
    td, yd = decimate(t, y, 400)
    assert len(td) <= 400
    assert np.all(np.diff(td) > 0)
    assert np.nanmax(yd) == 50.0 and np.nanmin(yd) == np.nanmin(y)
    gap = np.flatnonzero(np.isnan(yd))
    assert len(gap) == 1 and 7.0 <= td[gap[0]] < 7.01
    t_short, y_short = decimate(t[:300], y[:300], 400)  # short lines are left as they are
    assert np.array_equal(t_short, t[:300]) and np.array_equal(y_short, y[:300])
