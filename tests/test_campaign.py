"""The campaign end to end on a small real protocol: resume after SIGINT and SIGKILL, the Dask
backend, and the report's numbers against a hand count from the result files.

The small campaign is the ``touch`` process at A and B with every method on seeds 1-2, with
overrides that make some runs fail (a +/-10 mm uncertain plate height against a 1.6 s contact
timeout), so the counts have successes and failures to get right.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest
from procs import alive, children

from blendctl.experiments.campaign import CampaignSpec, plan, run_campaign
from blendctl.experiments.report import build_report, collect, wilson
from blendctl.runlog import read_run

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

OVERRIDES = ("simulation.randomisation.fixture_height_m=0.01", "bos.1.timeout_s=1.6")
SMALL_CAMPAIGN = CampaignSpec(
    variants=("touch",),
    positions=("A", "B"),
    methods=("learned", "baseline", "oracle"),
    trials=2,
    overrides=OVERRIDES,
)
N_RUNS = 12


def _cli(out: Path, *extra: str) -> list[str]:
    cmd = [sys.executable, "-m", "blendctl.cli", "campaign", "--variants", "touch", "--positions", "A,B"]
    cmd += ["--methods", "learned,baseline,oracle", "--trials", "2", "--workers", "2", "--out", str(out)]
    for o in OVERRIDES:
        cmd += ["--set", o]
    return cmd + list(extra)


def _results(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "runs" / "touch").glob("*.json"))}


def _outcomes(out: Path) -> dict[str, tuple[bool, str, float]]:
    return {k: (r["success"], r["reason"], r["duration_s"]) for k, r in _results(out).items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted run of the small campaign, through the CLI as a user runs it."""
    out = tmp_path_factory.mktemp("campaign") / "ref"
    proc = subprocess.run(_cli(out), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"{N_RUNS}/{N_RUNS} runs done (0 kept" in proc.stdout
    return out


def test_reference_campaign_has_every_run_once_with_its_overrides(reference: Path) -> None:
    results = _results(reference)
    assert len(results) == N_RUNS
    assert {p.stem for p in (reference / "runs" / "touch").glob("*.mcap")} == set(results)
    assert not any((reference / ".partial").iterdir())
    reasons = {r["reason"] for r in results.values()}
    assert "success" in reasons and reasons - {"success"}, "the overrides should make some runs fail"
    campaign = json.loads((reference / "campaign.json").read_text())
    assert campaign["spec"]["overrides"] == list(OVERRIDES)
    for stem in results:
        meta = read_run(reference / "runs" / "touch" / f"{stem}.mcap").metadata
        assert json.loads(meta["overrides"]) == list(OVERRIDES)
        assert meta["campaign_id"] == campaign["id"]
        assert "timeout_s: 1.6" in meta["recipe_yaml"] and "fixture_height_m: 0.01" in meta["recipe_yaml"]


def test_rerun_of_a_finished_campaign_runs_nothing(reference: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    before = _outcomes(copy)
    proc = subprocess.run(_cli(copy), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"{N_RUNS}/{N_RUNS} runs done ({N_RUNS} kept" in proc.stdout
    assert _outcomes(copy) == before


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_interrupted_campaign_run_again_gives_the_same_counts(
    reference: Path, tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "c"
    # default Ctrl-C handling in the child even where this suite runs with SIGINT ignored (a
    # background job of a non-interactive shell: Python then installs no KeyboardInterrupt handler)
    proc = subprocess.Popen(
        _cli(out),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 300
    workers: list[int] = []
    while len(list((out / "runs").glob("*/*.json"))) < 2:
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.monotonic() < deadline, "the campaign made no progress"
        workers = children(proc.pid) or workers
        time.sleep(0.1)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    if sig == signal.SIGINT:
        assert proc.returncode == 130, stderr[-2000:]
        assert "interrupted" in stderr
    else:
        assert proc.returncode == -signal.SIGKILL
    kept = len(_results(out))
    assert 2 <= kept < N_RUNS, "the signal should land mid-campaign"
    # the workers do not outlive their campaign (a killed parent's orphans stop themselves)
    end = time.monotonic() + 15
    while any(alive(p) for p in workers) and time.monotonic() < end:
        time.sleep(0.2)
    assert not [p for p in workers if alive(p)]

    again = subprocess.run(_cli(out), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{N_RUNS}/{N_RUNS} runs done ({kept} kept" in again.stdout
    assert _outcomes(out) == _outcomes(reference)
    assert {p.stem for p in (out / "runs" / "touch").glob("*.mcap")} == set(_results(out))
    assert not any((out / ".partial").iterdir())
    ref_report, new_report = build_report(collect(reference)), build_report(collect(out))
    assert new_report.success == ref_report.success
    assert new_report.failures == ref_report.failures


def test_resume_reruns_kept_runs_whose_logs_are_broken(reference: Path, tmp_path: Path) -> None:
    """Issue 30: a truncated log, and one changed in place, beside their results: the next
    invocation says so, runs both again, and the report counts every run; files get the umask."""
    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    logs = copy / "runs" / "touch"
    cut = logs / "A-oracle-s1.mcap"
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    changed = logs / "B-baseline-s2.mcap"
    data = bytearray(changed.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside a chunk of steps: its outcome event still reads
    changed.write_bytes(bytes(data))
    umask = os.umask(0o022)
    os.umask(umask)
    proc = subprocess.run(_cli(copy), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"{N_RUNS}/{N_RUNS} runs done ({N_RUNS - 2} kept" in proc.stdout
    for stem in ("A-oracle-s1", "B-baseline-s2"):
        assert f"ran again touch/{stem}" in proc.stderr, proc.stderr
    assert _outcomes(copy) == _outcomes(reference)
    for stem in ("A-oracle-s1", "B-baseline-s2"):
        assert read_run(logs / f"{stem}.mcap").outcome is not None
    rep = build_report(collect(copy))
    assert rep.n_runs == N_RUNS and not rep.skipped
    for path in (copy / "campaign.json", cut, logs / "A-oracle-s1.json"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path


def test_report_agrees_with_a_hand_count_of_the_result_files(reference: Path) -> None:
    rep = build_report(collect(reference))
    results = list(_results(reference).values())
    assert rep.n_runs == N_RUNS and not rep.skipped
    # success per variant, position and method, with the Wilson score interval by its formula
    z = 1.959963984540054
    for row in rep.success:
        group = [r for r in results if (r["position"], r["method"]) == (row.position, row.method)]
        k, n = sum(r["success"] for r in group), len(group)
        assert (row.successes, row.n) == (k, n)
        p = k / n
        centre, half = (p + z * z / (2 * n)), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        assert row.ci_low == pytest.approx((centre - half) / (1 + z * z / n), abs=1e-9)
        assert row.ci_high == pytest.approx((centre + half) / (1 + z * z / n), abs=1e-9)
    assert len(rep.success) == 6
    # completion time of successful runs per method (Table III), sample std
    for row in rep.completion:
        times = [r["completion_time_s"] for r in results if r["method"] == row.method and r["success"]]
        assert row.n_success == len(times)
        if times:
            assert row.mean_s == pytest.approx(sum(times) / len(times))
        if len(times) > 1:
            mean = sum(times) / len(times)
            std = math.sqrt(sum((t - mean) ** 2 for t in times) / (len(times) - 1))
            assert row.std_s == pytest.approx(std)
    # tank minimum per run (Fig. 5)
    for row in rep.tank:
        mins = [r["tank_min_j"] for r in results if r["method"] == row.method]
        assert (row.min_j, row.max_j, row.n) == (
            pytest.approx(min(mins)),
            pytest.approx(max(mins)),
            4,  # 2 positions x 2 seeds
        )
    # failures by reason
    counted = {(f.position, f.method, f.reason): f.count for f in rep.failures}
    by_hand: dict[tuple[str, str, str], int] = {}
    for r in results:
        if not r["success"]:
            key = (r["position"], r["method"], r["reason"])
            by_hand[key] = by_hand.get(key, 0) + 1
    assert counted == by_hand
    # the learned runs' detector fires against the true ends, read from the events by hand
    delays = []
    for r in results:
        if r["method"] != "learned":
            continue
        events = read_run(reference / r["log"]).events
        true_end = {e["index"]: e["t_s"] for e in events if e["kind"] == "true_end"}
        for e in events:
            if e["kind"] == "bo_end" and e["bo"] == "establish_contact" and e["index"] in true_end:
                delays.append(1e3 * (e["t_s"] - true_end[e["index"]]))
    row = next(s for s in rep.switching if (s.method, s.bo_kind) == ("learned", "establish_contact"))
    assert row.decided_by == "model establish_contact"
    decided = {(s.method, s.bo_kind): s.decided_by for s in rep.switching}
    assert decided[("oracle", "establish_contact")] == "ground truth"
    assert decided[("oracle", "move_to_pose")] == "recipe condition"  # no true end to switch on
    assert decided[("baseline", "move_to_pose")] == "position threshold"
    assert row.n >= len(delays) > 0
    assert row.min_ms == pytest.approx(min(delays)) and row.max_ms == pytest.approx(max(delays))
    # the real-time factor: simulated over loop wall time, summed per method
    for row in rep.speed:
        group = [r for r in results if r["method"] == row.method]
        rtf = sum(r["duration_s"] for r in group) / sum(r["loop_wall_s"] for r in group)
        assert row.rtf_overall == pytest.approx(rtf, rel=1e-6)


def test_wilson_interval_is_the_specs() -> None:
    lo, hi = wilson(8, 10)  # docs/design.md: 10 trials at 8/10 span about 0.49-0.94
    assert (round(lo, 2), round(hi, 2)) == (0.49, 0.94)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0


def test_dask_backend_gives_the_local_pools_counts(reference: Path, tmp_path: Path) -> None:
    pytest.importorskip(
        "distributed", reason="the cluster extra is not installed (pip install -e '.[cluster]')"
    )
    state = run_campaign(SMALL_CAMPAIGN, tmp_path / "dask", workers=2, backend="dask")
    assert (state.done, state.total, state.errors) == (N_RUNS, N_RUNS, [])
    assert _outcomes(tmp_path / "dask") == _outcomes(reference)


def test_campaign_refuses_bad_specs_and_a_folder_of_other_overrides(reference: Path, tmp_path: Path) -> None:
    from blendctl.errors import BlendctlError, RecipeError

    with pytest.raises(BlendctlError, match="unknown teleport"):
        plan(CampaignSpec(variants=("touch",), methods=("teleport",)))
    with pytest.raises(BlendctlError, match="names one twice"):
        plan(CampaignSpec(variants=("touch", "touch")))
    with pytest.raises(BlendctlError, match="unknown position 'C'"):
        plan(CampaignSpec(variants=("touch",), positions=("C",)))
    with pytest.raises(RecipeError, match="fixture_offst_m"):
        plan(CampaignSpec(variants=("touch",), overrides=("simulation.randomisation.fixture_offst_m=0.1",)))
    with pytest.raises(BlendctlError, match="no trained model"):
        plan(CampaignSpec(variants=("touch",), models_dir=str(tmp_path)))
    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    other = CampaignSpec(variants=("touch",), positions=("A",), methods=("oracle",), trials=1)
    with pytest.raises(BlendctlError, match="must not mix"):
        run_campaign(other, copy, workers=1)
    from dataclasses import replace

    from blendctl.recipe import models_dir

    with pytest.raises(BlendctlError, match="--models"):  # learned runs of other models must not mix either
        run_campaign(replace(SMALL_CAMPAIGN, models_dir=str(models_dir())), copy, workers=1)
    with pytest.raises(BlendctlError, match="unknown 'slurm'"):
        run_campaign(SMALL_CAMPAIGN, copy, workers=1, backend="slurm")


def test_campaign_cli_says_what_is_wrong(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "blendctl.cli",
            "campaign",
            "--variants",
            "nosuch",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "nosuch" in proc.stderr and "Traceback" not in proc.stderr
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "blendctl.cli",
            "campaign",
            "--variants",
            "touch",
            "--set",
            "bos.9.timeout_s=1",
            "--out",
            str(tmp_path / "y"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 2
    assert "no item 9" in proc.stderr and "Traceback" not in proc.stderr


def _report_cli(folder: Path, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "blendctl.cli",
            "report",
            str(folder),
            "--out",
            str(tmp_path / "rep"),
            "--no-plots",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "COLUMNS": "250"},
    )


def test_report_on_a_folder_without_logs_exits_2(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    proc = _report_cli(tmp_path / "empty", tmp_path)
    assert proc.returncode == 2 and "no *.mcap run logs" in proc.stderr and "Traceback" not in proc.stderr
    proc = _report_cli(tmp_path / "missing", tmp_path)
    assert proc.returncode == 2 and "no such folder" in proc.stderr


def test_report_skips_and_names_corrupt_truncated_and_foreign_version_logs(
    reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from blendctl import executor
    from blendctl.recipe import load_recipe, recipes_dir

    folder = tmp_path / "mixed"
    shutil.copytree(reference, folder)
    logs = folder / "runs" / "touch"
    (logs / "corrupt.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(5000))
    whole = (logs / "A-oracle-s1.mcap").read_bytes()
    (logs / "truncated.mcap").write_bytes(whole[: len(whole) // 2])
    # a real run whose log names another code version
    monkeypatch.setattr(executor, "code_version", lambda: "0.0.1+elsewhere")
    path = recipes_dir() / "touch.yaml"
    executor.run_trial(load_recipe(path), path.read_text(), "A", "oracle", 7, logs / "A-oracle-s7.mcap")

    proc = _report_cli(folder, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    for name, why in (
        ("corrupt.mcap", "corrupt"),
        ("truncated.mcap", "truncated"),
        ("A-oracle-s7.mcap", "0.0.1+elsewhere"),
    ):
        line = next((ln for ln in proc.stderr.splitlines() if name in ln), "")
        assert "skipped" in line and why in line, (name, proc.stderr)
    assert f"{N_RUNS} runs of code version" in proc.stdout
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert rep["success"] == [asdict(r) for r in build_report(collect(reference)).success]
    assert len(rep["skipped"]) == 3
    assert "Skipped logs (3)" in (tmp_path / "rep" / "report.md").read_text()

    # nothing usable left: exit 2, every bad log named
    only_bad = tmp_path / "bad"
    only_bad.mkdir()
    shutil.copy(logs / "corrupt.mcap", only_bad)
    shutil.copy(logs / "truncated.mcap", only_bad)
    proc = _report_cli(only_bad, tmp_path)
    assert proc.returncode == 2
    assert (
        "corrupt.mcap" in proc.stderr and "truncated.mcap" in proc.stderr and "Traceback" not in proc.stderr
    )


def test_report_writes_tables_and_nonempty_plots(reference: Path, tmp_path: Path) -> None:
    from blendctl.experiments.report import TABLES, write_report

    written = write_report(build_report(collect(reference)), tmp_path / "rep")
    names = {p.name for p in written}
    assert {"report.md", "report.json", *(f"{t}.csv" for t in TABLES)} <= names
    pngs = [p for p in written if p.suffix == ".png"]
    assert {p.name for p in pngs} == {
        "success.png",
        "completion.png",
        "tank_min.png",
        "switching.png",
        "touch-A-learned-s1.png",
    }
    import matplotlib.image

    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert img[..., :3].std() > 0.05, f"{p.name} looks blank"
    success_csv = (tmp_path / "rep" / "success.csv").read_text().splitlines()
    assert success_csv[0].startswith("variant,position,method,n,successes,rate,ci_low,ci_high")
    assert len(success_csv) == 1 + 6
