"""endolab.studies: seeding, the Parquet store and its schema versions, execution on Dask, the CLI."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from endolab.cli import main as cli_main
from endolab.errors import DataError, InputError
from endolab.experiments.catalogue import get_study
from endolab.studies import (
    SCHEMA_VERSION,
    Catalogue,
    Study,
    StudyStore,
    default_store,
    grid_union,
    load_results,
    one_at_a_time,
    run_in_process,
    run_study,
    store_path,
    study_status,
    summary_table,
    trial_seed,
)
from endolab.studies.examples import failing_trial, pivot_trial, random_trial

pytestmark = (
    pytest.mark.slow
)  # experiment level: study runs and the three papers' studies (stage 2 of make test)

RESULTS = ["grid_index", "trial_index", "noise_mm", "n_poses", "tip_err_mm", "rms_mm"]


def pivot(trials=8, seed=5, name="piv") -> Study:
    return Study(name, pivot_trial, {"noise_mm": [0.1, 0.5], "n_poses": [8, 30]}, trials=trials, seed=seed)


@pytest.fixture(scope="module")
def threaded_client():
    """Four single-threaded workers in this process (fast to start; tests the Client path)."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=4, threads_per_worker=1, processes=False, dashboard_address=":0")
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


# ---- seeding and the definition -------------------------------------------------------------------


def test_trial_seed_is_the_spawned_child_of_the_master_seed():
    root = np.random.SeedSequence(1234)
    child = root.spawn(3)[2].spawn(5)[4]
    np.testing.assert_array_equal(trial_seed(1234, 2, 4).generate_state(8), child.generate_state(8))
    assert not np.array_equal(
        trial_seed(1234, 2, 4).generate_state(4), trial_seed(1234, 4, 2).generate_state(4)
    )


def test_study_id_hashes_the_definition():
    a, b = pivot(), pivot()
    assert a.study_id == b.study_id and len(a.study_id) == 16
    assert pivot(trials=9).study_id != a.study_id
    assert pivot(seed=6).study_id != a.study_id
    assert (
        Study("piv", random_trial, {"noise_mm": [0.1, 0.5], "n_poses": [8, 30]}, trials=8, seed=5).study_id
        != a.study_id
    )
    assert a.trial_name == "endolab.studies.examples:pivot_trial"


def test_grid_helpers():
    assert one_at_a_time({"n": 10, "d": 1.0}, n=[5, 10, 20], d=[2.0]) == [
        {"n": 10, "d": 1.0},
        {"n": 5, "d": 1.0},
        {"n": 20, "d": 1.0},
        {"n": 10, "d": 2.0},
    ]
    s = Study("g", random_trial, {"a": [1, 2], "b": "x"})  # a single value is a fixed parameter
    assert s.points == ({"a": 1, "b": "x"}, {"a": 2, "b": "x"})
    assert len(grid_union({"a": [1, 2]}, [{"a": 2}, {"a": 3}])) == 3


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"grid": {}}, "grid"),
        ({"grid": []}, "grid"),
        ({"grid": {"a": []}}, r"grid\['a'\]"),
        ({"grid": {"a": [[1, 2]]}}, r"grid\['a'\]\[0\]"),
        ({"grid": [{"a": 1}, {"a": 1}]}, "grid points 0 and 1"),
        ({"grid": {"status": [1]}}, "reserved"),
        ({"trial": 3}, "trial must be a callable"),
        ({"trials": 0}, "trials must be an integer >= 1"),
        ({"trials": 2.5}, "trials must be an integer"),
        ({"seed": -1}, "seed must be an integer >= 0"),
        ({"name": "a b"}, "name must be"),
    ],
)
def test_bad_study_definitions_raise_input_errors_naming_the_argument(kwargs, match):
    args = {"name": "s", "trial": random_trial, "grid": {"a": [1]}, "trials": 1, "seed": 0, **kwargs}
    with pytest.raises(InputError, match=match):
        Study(**args)


def test_bad_run_arguments(tmp_path):
    s = pivot(trials=1)
    with pytest.raises(InputError, match="client must be"):
        run_study(s, store=tmp_path, client=42, progress=False)
    with pytest.raises(InputError, match="n_workers"):
        run_study(s, store=tmp_path, n_workers=0, progress=False)
    with pytest.raises(InputError, match="chunk_size"):
        run_study(s, store=tmp_path, client="inprocess", chunk_size=0, progress=False)
    with pytest.raises(InputError, match="progress must be"):
        run_study(s, store=tmp_path, client="inprocess", progress="yes")
    with pytest.raises(InputError, match="study must be"):
        run_study("piv", store=tmp_path)


def test_unknown_study_name_lists_the_registered_ones():
    with pytest.raises(
        InputError, match=r"study 'no-such-study' is not registered; choose one of .*handeye-design"
    ):
        get_study("no-such-study")
    with pytest.raises(InputError, match="cannot import module"):
        get_study("no_such_module:f")
    with pytest.raises(InputError, match="has no attribute"):
        get_study("endolab.studies.examples:nothing")


def test_registry_resolves_paths_and_user_factories():
    s = get_study("endolab.studies.examples:pivot_study", fast=True)
    assert s.name == "pivot-demo" and s.trials == 5
    assert get_study("pivot-demo", fast=False).trials == 200
    catalogue = Catalogue({"demo": ("endolab.studies.examples:pivot_study", "a demo")})
    catalogue.register("my-pivot", lambda fast: pivot(trials=2 if fast else 4), "test")
    assert catalogue.get("my-pivot", fast=True).trials == 2
    assert catalogue.get("demo", fast=True).trials == 5
    assert catalogue.names() == {"demo": "a demo", "my-pivot": "test"}
    with pytest.raises(InputError, match="catalogue's own"):
        catalogue.register("demo", lambda fast: pivot())
    with pytest.raises(InputError, match="not registered; choose one of \\['demo', 'my-pivot'\\]"):
        catalogue.get("pivot-demo")


def test_the_study_engine_knows_no_experiment():
    assert Catalogue().names() == {}
    with pytest.raises(InputError, match="not registered"):
        Catalogue().get("paper001-board-motion")


# ---- running ------------------------------------------------------------------------------------


def _results(study, root) -> pd.DataFrame:
    return load_results(study, root)[RESULTS].reset_index(drop=True)


def test_results_are_bitwise_identical_in_process_and_on_1_2_4_workers(tmp_path, threaded_client):
    s = pivot(trials=10)
    ref_run = run_study(s, store=tmp_path / "inproc", client="inprocess", progress=False)
    assert ref_run.n_run == s.n_trials == 40
    ref = _results(s, tmp_path / "inproc")
    runs = {
        "1 process": dict(n_workers=1),
        "2 processes": dict(n_workers=2, chunk_size=3),
        "4 threads": dict(client=threaded_client, chunk_size=1),
    }
    for label, kw in runs.items():
        r = run_study(s, store=tmp_path / label.replace(" ", "_"), progress=False, **kw)
        assert r.n_run == 40 and r.n_failed == 0, label
        pd.testing.assert_frame_equal(_results(s, tmp_path / label.replace(" ", "_")), ref, check_exact=True)
    assert np.all(ref.tip_err_mm > 0) and ref.tip_err_mm.nunique() == 40  # distinct seeds, real numbers
    direct = run_in_process(s)[RESULTS].reset_index(drop=True)  # an experiment's direct path
    pd.testing.assert_frame_equal(direct, ref, check_exact=True)


def test_a_failing_trial_is_recorded_and_the_study_goes_on(tmp_path, threaded_client):
    grid = [{"x": 1, "fail": False}, {"x": 2, "fail": True}, {"x": 3, "fail": False}]
    s = Study("fail", failing_trial, grid, trials=3, seed=1)
    for label, client in (("inproc", "inprocess"), ("dask", threaded_client)):
        r = run_study(s, store=tmp_path / label, client=client, progress=False)
        assert (r.n_run, r.n_failed) == (9, 3)
        df = load_results(s, tmp_path / label)
        bad = df[df.status == "error"]
        assert set(bad.x) == {2} and len(bad) == 3
        assert set(bad.error_type) == {"ValueError"}
        assert bad.error_message.str.contains("fails on purpose").all()
        assert df[df.status == "ok"].u.notna().all() and bad.u.isna().all()
    st = study_status(s, tmp_path / "inproc")
    assert (st["n_done"], st["n_failed"], st["n_left"]) == (9, 3, 0)
    assert st["first_error"].startswith("ValueError: this trial fails on purpose")
    again = run_study(s, store=tmp_path / "inproc", client="inprocess", progress=False, retry_errors=True)
    assert (again.n_run, again.n_failed, again.n_skipped) == (3, 3, 6)
    raw = StudyStore.for_study(s, tmp_path / "inproc").load(dedupe=False)
    assert len(raw) == 12 and len(load_results(s, tmp_path / "inproc")) == 9


def test_a_trial_returning_bad_rows_is_an_error_not_a_crash(tmp_path):
    s = Study("badrow", slice, {"a": [1]}, trials=2)  # slice(params, seed) returns a slice, not a dict
    r = run_study(s, store=tmp_path, client="inprocess", progress=False)
    assert r.n_failed == 2
    assert load_results(s, tmp_path).error_message.str.contains("must return a dict").all()


def test_an_unchanged_finished_study_does_no_work(tmp_path):
    s = pivot(trials=3)
    first = run_study(s, store=tmp_path, client="inprocess", progress=False)
    parts = StudyStore.for_study(s, tmp_path).part_files()
    stamps = [p.stat().st_mtime_ns for p in parts]
    manifest = (store_path(s, tmp_path) / "manifest.json").read_text()
    calls = []
    again = run_study(s, store=tmp_path, progress=calls.append)  # default client: would start a cluster
    assert (first.n_run, again.n_run, again.n_skipped, again.scheduler) == (12, 0, 12, "none")
    assert calls == []  # no progress, no cluster
    assert StudyStore.for_study(s, tmp_path).part_files() == parts
    assert [p.stat().st_mtime_ns for p in parts] == stamps
    assert (store_path(s, tmp_path) / "manifest.json").read_text() == manifest


def test_progress_callback_reports_start_updates_and_end(tmp_path):
    events = []
    s = Study("prog", random_trial, {"a": [1, 2]}, trials=20)
    run_study(s, store=tmp_path, client="inprocess", progress=events.append, chunk_size=7)
    assert events[0]["event"] == "start" and events[0]["scheduler"] == "in-process"
    assert events[-1]["event"] == "end" and events[-1]["done"] == events[-1]["total"] == 40
    updates = [e for e in events if e["event"] == "update"]
    assert [e["done"] for e in updates] == sorted(e["done"] for e in updates) and len(updates) == 6
    assert updates[-1]["rate_per_s"] > 0 and updates[-1]["eta_s"] == 0


def test_a_progress_bar_writes_through_tqdm_to_stderr(tmp_path, capsys):
    run_study(Study("bar", random_trial, {"a": [1]}, trials=5), store=tmp_path, client="inprocess")
    out, err = capsys.readouterr()
    assert out == ""
    assert "bar: 5 of 5 trials to run on in-process" in err and "trial/s" in err


# ---- resume after SIGKILL -----------------------------------------------------------------------

_KILLED = textwrap.dedent(
    """
    import sys
    from endolab.studies import Study, run_study
    from endolab.studies.examples import random_trial

    if __name__ == "__main__":
        study = Study("resume", random_trial, {"g": [0, 1, 2, 3], "sleep_s": 0.004}, trials=100, seed=9)
        run_study(study, store=sys.argv[1], client="inprocess", progress=False, flush_s=0.1, chunk_size=5)
    """
)


def test_resume_after_sigkill_loses_and_repeats_no_trial(tmp_path):
    study = Study("resume", random_trial, {"g": [0, 1, 2, 3], "sleep_s": 0.004}, trials=100, seed=9)
    script = tmp_path / "killed.py"
    script.write_text(_KILLED)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "store")])
    st = StudyStore.for_study(study, tmp_path / "store")
    deadline = time.monotonic() + 30
    while len(st.part_files()) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the study finished before it could be killed"
    before = st.load(dedupe=False)
    assert 0 < len(before) < study.n_trials
    r = run_study(study, store=tmp_path / "store", client="inprocess", progress=False)
    assert r.n_skipped == len(before) and r.n_run == study.n_trials - len(before)
    raw = st.load(dedupe=False)
    assert len(raw) == study.n_trials
    assert not raw.duplicated(["grid_index", "trial_index"]).any()
    ref_study = Study("resume", random_trial, {"g": [0, 1, 2, 3], "sleep_s": 0.0}, trials=100, seed=9)
    assert ref_study.study_id != study.study_id  # sleep_s is part of the grid; the draws do not use it
    run_study(ref_study, store=tmp_path / "ref", client="inprocess", progress=False)
    cols = ["grid_index", "trial_index", "u", "z", "k"]
    pd.testing.assert_frame_equal(
        load_results(study, tmp_path / "store")[cols],
        load_results(ref_study, tmp_path / "ref")[cols],
        check_exact=True,
    )


# ---- the store's schema -------------------------------------------------------------------------


def test_schema_version_is_in_the_manifest_and_every_part(tmp_path):
    s = pivot(trials=2)
    run_study(s, store=tmp_path, client="inprocess", progress=False)
    st = StudyStore.for_study(s, tmp_path)
    man = json.loads((st.path / "manifest.json").read_text())
    assert man["schema_version"] == SCHEMA_VERSION == 1
    assert man["study_id"] == s.study_id and man["definition"] == s.definition()
    meta = pq.read_schema(st.part_files()[0]).metadata
    assert meta[b"endolab.studies.schema_version"] == b"1"
    assert meta[b"endolab.studies.study_id"] == s.study_id.encode()
    df = load_results(s, tmp_path)
    assert {"code_version", "git_commit", "elapsed_s", "seed_entropy", "spawn_key"} <= set(df.columns)
    assert list(df.spawn_key.iloc[3]) == [int(df.grid_index.iloc[3]), int(df.trial_index.iloc[3])]
    assert (df.elapsed_s > 0).all() and (df.seed_entropy == 5).all()


def _write_v0_store(study: Study, root, keys) -> None:
    """A store as the pre-release prototype wrote it (schema 0; see endolab.studies.store)."""
    d = store_path(study, root)
    (d / "parts").mkdir(parents=True)
    (d / "manifest.json").write_text(
        json.dumps(
            {
                "format": "endolab-study",
                "version": 0,
                "study_id": study.study_id,
                "study": study.definition(),
                "created_utc": "2025-01-01T00:00:00+00:00",
            }
        )
    )
    rows = []
    for g, t in keys:
        params = study.points[g]
        res = pivot_trial(params, trial_seed(study.seed, g, t)) if (g, t) != keys[-1] else {}
        rows.append(
            {
                **params,
                **res,
                "grid_index": g,
                "trial_index": t,
                "seed": study.seed,
                "ok": bool(res),
                "error": "" if res else "ConvergenceError: did not converge",
                "duration_s": 0.01,
                "version": "0.0.9",
            }
        )
    table = pa.Table.from_pylist(rows).replace_schema_metadata({b"endolab.studies.version": b"0"})
    pq.write_table(table, d / "parts" / "part-00000000000000000001-1-000000.parquet")


def test_a_store_written_by_schema_0_still_loads_and_resumes(tmp_path):
    s = pivot(trials=3)
    keys = [(0, 0), (0, 1), (1, 2), (3, 0)]
    _write_v0_store(s, tmp_path, keys)
    df = load_results(s, tmp_path)
    assert list(zip(df.grid_index, df.trial_index, strict=True)) == keys
    assert list(df.status) == ["ok", "ok", "ok", "error"]
    assert df.error_type.iloc[3] == "ConvergenceError" and df.error_message.iloc[3] == "did not converge"
    assert (df.seed_entropy == 5).all() and list(df.spawn_key.iloc[2]) == [1, 2]
    assert (df.code_version == "0.0.9").all() and df.elapsed_s.iloc[0] == 0.01
    assert StudyStore.for_study(s, tmp_path).manifest()["upgraded_from"] == 0
    r = run_study(s, store=tmp_path, client="inprocess", progress=False)
    assert (r.n_skipped, r.n_run) == (4, s.n_trials - 4)
    assert json.loads((store_path(s, tmp_path) / "manifest.json").read_text())["schema_version"] == 1
    full = load_results(s, tmp_path)
    assert len(full) == s.n_trials and full.status.value_counts()["ok"] == s.n_trials - 1
    fresh_root = tmp_path / "fresh"
    run_study(s, store=fresh_root, client="inprocess", progress=False)
    ok = full.status == "ok"
    pd.testing.assert_series_equal(
        full.tip_err_mm[ok], load_results(s, fresh_root).tip_err_mm[ok], check_exact=True
    )


def test_a_newer_schema_is_refused_with_a_clear_message(tmp_path):
    s = pivot(trials=1)
    run_study(s, store=tmp_path, client="inprocess", progress=False)
    st = StudyStore.for_study(s, tmp_path)
    part = st.part_files()[0]
    t = pq.read_table(part)
    pq.write_table(t.replace_schema_metadata({b"endolab.studies.schema_version": b"99"}), part)
    _rename_to_its_hash(part)  # as a newer endolab would have named it
    with pytest.raises(InputError, match="newer than this endolab reads"):
        load_results(s, tmp_path)


def _rename_to_its_hash(part):
    """Give a rewritten part the name its new bytes hash to (``part-<ns>-<pid>-<n>-<sha16>.parquet``)."""
    import hashlib

    stem = part.name.rsplit("-", 1)[0]
    part.rename(part.with_name(f"{stem}-{hashlib.sha256(part.read_bytes()).hexdigest()[:16]}.parquet"))


def test_a_store_of_another_study_is_not_overwritten(tmp_path):
    a, b = pivot(trials=1), pivot(trials=2)
    run_study(a, store=tmp_path, client="inprocess", progress=False)
    store_path(b, tmp_path).parent.mkdir(exist_ok=True)
    os.rename(store_path(a, tmp_path), store_path(b, tmp_path))
    with pytest.raises(InputError, match="holds study"):
        run_study(b, store=tmp_path, client="inprocess", progress=False)


# ---- damaged and foreign parts, a lost manifest (issue 16: D5, D6, D14) ---------------------------


def _damage_part(part, how):
    data = part.read_bytes()
    if how == "empty":
        part.write_bytes(b"")
    elif how == "truncated":
        part.write_bytes(data[: len(data) // 2])
    elif how == "junk":
        part.write_bytes(b"not a parquet file at all\n" * 10)
    elif how == "flipped":  # 64 bytes in the middle: `run` used to read past them ("nothing to run")
        mid = len(data) // 3
        part.write_bytes(data[:mid] + bytes(b ^ 0x55 for b in data[mid : mid + 64]) + data[mid + 64 :])


@pytest.mark.parametrize("how", ["empty", "truncated", "junk", "flipped"])
def test_a_damaged_part_is_named_quarantined_and_run_again(tmp_path, how):
    """D5: one damaged part blocked status, report and run with an error that named no file."""
    s = pivot(trials=3)
    run_study(s, store=tmp_path, client="inprocess", progress=False, chunk_size=3, flush_s=0)
    st = StudyStore.for_study(s, tmp_path)
    victim = st.part_files()[1]  # one part per chunk of 3 trials
    n_lost = len(pd.read_parquet(victim))
    _damage_part(victim, how)
    status = study_status(s, tmp_path)
    assert status["n_done"] == s.n_trials - n_lost == s.n_trials - 3
    assert status["quarantined"][0][0] == victim.name and not victim.exists()
    assert (st.path / "parts" / "quarantine" / f"{victim.name}.reason.txt").is_file()
    r = run_study(s, store=tmp_path, client="inprocess", progress=False)
    assert r.n_run == s.n_trials - status["n_done"]
    assert study_status(s, tmp_path)["n_done"] == s.n_trials
    ref = run_in_process(s)
    pd.testing.assert_frame_equal(load_results(s, tmp_path)[RESULTS], ref[RESULTS], check_exact=True)


def test_a_damaged_part_is_named_by_every_command(tmp_path, capsys):
    s = get_study("pivot-demo", fast=True)
    run_study(s, store=tmp_path, client="inprocess", progress=False)
    part = StudyStore.for_study(s, tmp_path).part_files()[0]
    part.write_bytes(b"")
    assert _cli(["study", "status", "pivot-demo", "--fast", "--store", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "0 of 30 done, 0 failed, 30 left" in out and f"quarantined  {part.name}: empty (0 bytes)" in out
    assert (
        _cli(["study", "run", "pivot-demo", "--fast", "--store", str(tmp_path), "--scheduler", "inprocess"])
        == 0
    )
    assert "ran 30 trials" in capsys.readouterr().out


def test_another_studys_parts_are_refused_by_name(tmp_path):
    """D6: another study's parts were counted ("2400 of 30 done, -2370 left")."""
    small, big = pivot(trials=1), pivot(trials=5)
    run_study(small, store=tmp_path / "a", client="inprocess", progress=False)
    run_study(big, store=tmp_path / "b", client="inprocess", progress=False)
    a, b = StudyStore.for_study(small, tmp_path / "a"), StudyStore.for_study(big, tmp_path / "b")
    for p in a.part_files():
        p.unlink()
    for p in b.part_files():
        shutil.copy(p, a.path / "parts" / p.name)
    status = study_status(small, tmp_path / "a")
    assert (status["n_done"], status["n_left"]) == (0, small.n_trials)
    assert [why for _, why in status["quarantined"]] == [
        f"belongs to study {big.study_id}, not {small.study_id}"
    ]
    # the rows of another study under this study's id in the metadata: refused by their coordinates
    rows = load_results(big, tmp_path / "b").assign(study_id=small.study_id).to_dict("records")
    for r in rows:
        r["spawn_key"] = list(r["spawn_key"])
    a.append(rows, study_id=small.study_id)
    status = study_status(small, tmp_path / "a")
    assert (
        status["n_done"] == 0
        and "outside this study's 4 grid points x 1 trials" in status["quarantined"][1][1]
    )
    assert run_study(small, store=tmp_path / "a", client="inprocess", progress=False).n_run == small.n_trials


def test_a_store_whose_manifest_is_gone_says_so(tmp_path):
    """D14: status said "(not started) 0 of 400 done" while report summarised all 400 trials."""
    s = pivot(trials=2)
    run_study(s, store=tmp_path, client="inprocess", progress=False)
    st = StudyStore.for_study(s, tmp_path)
    (st.path / "manifest.json").unlink()
    status = study_status(s, tmp_path)
    assert status["manifest_missing"] and status["n_done"] == s.n_trials  # counted against the study
    assert len(load_results(s, tmp_path)) == s.n_trials  # report agrees with status
    with pytest.raises(DataError, match=r"has 1 parts but no manifest.json"):
        StudyStore(st.path).load()  # nothing to check the parts against
    assert run_study(s, store=tmp_path, client="inprocess", progress=False).n_run == 0
    assert st.exists and not study_status(s, tmp_path)["manifest_missing"]


def test_a_damaged_manifest_is_a_data_error(tmp_path):
    s = pivot(trials=1)
    run_study(s, store=tmp_path, client="inprocess", progress=False)
    man = StudyStore.for_study(s, tmp_path).path / "manifest.json"
    for text in ("{", "[1, 2]", '{"schema_version": 1}'):
        man.write_text(text)
        with pytest.raises(DataError, match="manifest.json"):
            study_status(s, tmp_path)


# ---- runs that share a store (issue 16: D5's lock) -----------------------------------------------


def test_claims_of_a_live_run_are_left_to_it_and_a_dead_runs_are_taken_over(tmp_path):
    from endolab.io import study_files
    from endolab.studies.claims import block_size

    s = pivot(trials=3)
    st = StudyStore.for_study(s, tmp_path)
    st.open(s)
    claims = st.path / "claims"
    claims.mkdir()
    held = study_files.hold_lock(claims / "run-other-live.lock")  # another run, alive (this process)
    blocks = {str(b): "other-live" for b in range(4)} | {str(b): "other-dead" for b in range(4, 8)}
    (claims / "claims.json").write_text(json.dumps({"block_size": block_size(s.n_trials), "blocks": blocks}))
    r = run_study(s, store=tmp_path, client="inprocess", progress=False)
    assert (r.n_run, r.n_elsewhere) == (s.n_trials - 4, 4)  # a killed run's claims (4-7) were taken over
    assert sorted(k[0] * 3 + k[1] for k in st.done_keys()) == list(range(4, s.n_trials))
    held.release()  # the other run ends without storing anything: its trials are free again
    r = run_study(s, store=tmp_path, client="inprocess", progress=False)
    assert (r.n_run, r.n_elsewhere) == (4, 0) and len(st.load(dedupe=False)) == s.n_trials


SHARE_CHILD = textwrap.dedent("""
    import json, sys
    from endolab.studies import Study, run_study
    from endolab.studies.examples import random_trial
    study = Study("share", random_trial, {"sleep_s": [0.004], "x": list(range(40))}, trials=5, seed=3)
    r = run_study(study, store=sys.argv[1], client="inprocess", progress=False, chunk_size=4)
    print(json.dumps({"n_run": r.n_run, "n_elsewhere": r.n_elsewhere}))
""")


def test_two_concurrent_runs_on_one_store_share_the_trials(tmp_path):
    """D5: two runs on one store both computed every trial (800 rows for 400 trials)."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", SHARE_CHILD, str(tmp_path)], stdout=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    runs = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert sum(r["n_run"] for r in runs) == 200  # the study's size: no trial computed twice
    study = Study("share", random_trial, {"sleep_s": [0.004], "x": list(range(40))}, trials=5, seed=3)
    rows = StudyStore.for_study(study, tmp_path).load(dedupe=False)
    assert len(rows) == 200 and not rows.duplicated(["grid_index", "trial_index"]).any()
    assert sorted(rows.worker.value_counts()) == sorted(r["n_run"] for r in runs if r["n_run"])


# ---- report and CLI -----------------------------------------------------------------------------


def test_summary_table_groups_over_the_grid(tmp_path):
    s = pivot(trials=6)
    run_study(s, store=tmp_path, client="inprocess", progress=False)
    df = load_results(s, tmp_path)
    t = summary_table(df, s.parameter_names)
    assert len(t) == 4 and (t.n_trials == 6).all() and (t.n_failed == 0).all()
    g = df[(df.noise_mm == 0.5) & (df.n_poses == 8)].tip_err_mm
    row = t[(t.noise_mm == 0.5) & (t.n_poses == 8)].iloc[0]
    assert row.tip_err_mm_mean == pytest.approx(g.mean()) and row.tip_err_mm_sd == pytest.approx(g.std())
    assert row.tip_err_mm_n == 6
    # more noise, fewer poses: a larger tip error (what the solver must show on these seeds)
    small = t[(t.noise_mm == 0.1) & (t.n_poses == 30)].iloc[0]
    assert row.tip_err_mm_mean > 3 * small.tip_err_mm_mean
    with pytest.raises(InputError, match="not in the results"):
        summary_table(df, s.parameter_names, columns=["nope"])


def _cli(argv):
    return cli_main(argv)


def test_cli_run_status_report(tmp_path, capsys):
    store = str(tmp_path)
    assert (
        _cli(
            ["study", "run", "pivot-demo", "--fast", "--store", store, "--scheduler", "inprocess", "--quiet"]
        )
        == 0
    )
    assert "ran 30 trials (0 failed, 0 already stored)" in capsys.readouterr().out
    assert _cli(["study", "run", "pivot-demo", "--fast", "--store", store, "--quiet"]) == 0
    assert "nothing to run" in capsys.readouterr().out
    assert _cli(["study", "status", "pivot-demo", "--fast", "--store", store]) == 0
    assert "30 of 30 done, 0 failed, 0 left" in capsys.readouterr().out
    assert (
        _cli(["study", "report", "pivot-demo", "--fast", "--store", store, "--csv", str(tmp_path / "r.csv")])
        == 0
    )
    out = capsys.readouterr().out
    assert "tip_err_mm_mean" in out and "noise_mm" in out
    assert len(pd.read_csv(tmp_path / "r.csv")) == 6
    assert _cli(["study", "list"]) == 0
    assert "paper001-board-motion" in capsys.readouterr().out


def test_cli_errors_are_one_line_with_the_input_status(tmp_path, capsys):
    assert _cli(["study", "run", "nope", "--store", str(tmp_path)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("endolab study run: error: study 'nope' is not registered") and err.count("\n") == 1
    assert _cli(["study"]) == 2
    assert _cli(["study", "report", "pivot-demo", "--store", str(tmp_path)]) == 1  # nothing stored yet


# ---- the registered studies ---------------------------------------------------------------------


def test_paper_studies_have_the_papers_grids():
    full = get_study("paper001-board-motion")
    assert full.n_points == 3 and full.trials == 30  # 3 layouts x 30 trials; methods are columns
    assert {p["n_poses"] for p in full.points} == {30}
    assert get_study("paper001-poses").points[0]["pose_counts"] == "6,10,15,20,30,45"
    for name in (
        "paper001-poses",
        "paper001-distance",
        "paper002-tolerance",
        "handeye-design",
    ):
        fast, slow = get_study(name, fast=True), get_study(name)
        assert fast.n_trials < slow.n_trials and fast.name == slow.name == name


def test_design_trial_gives_errors_and_bounds():
    from endolab.experiments.design import NOMINAL, handeye_design_trial

    row = handeye_design_trial({**NOMINAL, "outlier_rate": 0.3}, trial_seed(40, 0, 0))
    assert not row["failed_ml"] and not row["failed_closed"]
    assert 0 < row["crlb_tip_mm"] < 2 and 0 < row["tip_err_mm_robust"] < 5
    assert row["n_glitched"] > 0 and row["flagged_robust"] > 0
    assert 1300 < row["marker_distance_mm"] < 1700


def _summary(values: dict) -> pd.DataFrame:
    """A hand-made design summary: tip RMSE of ml (robust/closed derived) per grid point."""
    rows = []
    for (n, s, d, o), e in values.items():
        rows.append(
            {
                "n_poses": n,
                "spread_deg": s,
                "distance_mm": d,
                "outlier_rate": o,
                "tip_rmse_mm_closed": 2 * e,
                "tip_rmse_mm_ml": e,
                "tip_rmse_mm_robust": e if o == 0 else e / 4,
                "crlb_tip_mm": 0.9 * e,
            }
        )
    return pd.DataFrame(rows)


DESIGN_GRID = {  # (poses, spread deg, distance mm, outlier rate) -> ML tip RMS (mm)
    (10, 20.0, 1500.0, 0.0): 0.50,
    (10, 40.0, 1500.0, 0.0): 0.30,
    (20, 20.0, 1500.0, 0.0): 0.25,
    (20, 40.0, 1500.0, 0.0): 0.18,
    (15, 30.0, 1500.0, 0.0): 0.28,
    (15, 30.0, 1000.0, 0.0): 0.22,
    (15, 30.0, 2200.0, 0.0): 0.61,
    (15, 30.0, 1500.0, 0.1): 1.20,
}


def test_recommendation_is_computed_from_the_numbers():
    from endolab.experiments.design import recommendation

    text = recommendation(_summary(DESIGN_GRID), 0.2)
    assert text.startswith("20 poses spread over 40 deg reach 0.18 mm RMS at the tip")
    assert "from 0.22 mm at 1.0 m to 0.61 mm at 2.2 m" in text
    assert "10 % glitched poses the ML solver's tip error is 1.20 mm and the robust solver's 0.30 mm" in text
    assert recommendation(_summary(DESIGN_GRID), 0.3).startswith("10 poses spread over 40 deg reach 0.30 mm")
    assert recommendation(_summary(DESIGN_GRID), 0.1).startswith("No tested acquisition reaches 0.1 mm")
    with pytest.raises(InputError, match="target_tip_mm"):
        recommendation(_summary(DESIGN_GRID), -1)


def test_the_default_store_is_studies_here_or_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("ENDOLAB_STUDIES_DIR", raising=False)
    assert str(default_store()) == "studies"
    monkeypatch.setenv("ENDOLAB_STUDIES_DIR", str(tmp_path))
    s = pivot(trials=1)
    run_study(s, client="inprocess", progress=False)
    assert store_path(s) == tmp_path / f"piv-{s.study_id}" and len(load_results(s)) == 4


def test_an_existing_client_reports_its_dashboard(tmp_path, threaded_client):
    events = []
    run_study(pivot(trials=1), store=tmp_path, client=threaded_client, progress=events.append)
    assert events[0]["dashboard_link"] == threaded_client.dashboard_link
    assert events[0]["scheduler"].startswith("Dask scheduler") and events[-1]["done"] == 4
    assert threaded_client.status == "running"  # a client it was given is not closed


def test_design_figure_draws_the_summary():
    import matplotlib

    matplotlib.use("Agg")
    from endolab.experiments.design import design_panels
    from endolab.plotting.studies import plot_design_study

    panels = design_panels(_summary(DESIGN_GRID))
    assert len(panels["poses"]) == 5 and list(panels["distance"].distance_mm) == [1000.0, 1500.0, 2200.0]
    fig = plot_design_study(panels, target=0.2)
    a, _, c, _ = fig.axes
    assert len(a.lines) == 3 * 2 + 1  # spreads 20, 30 (nominal), 40: error and bound each; the target
    bound = [ln for ln in c.lines if ln.get_label() == "Cramér-Rao bound"][0]
    np.testing.assert_allclose(bound.get_ydata(), 0.9 * np.array([0.22, 0.28, 0.61]))
