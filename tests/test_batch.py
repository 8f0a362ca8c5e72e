"""morph batch: jobs checked before any runs, each job's folder the same bytes as morph run's,
failures recorded with their exit class, --resume, and a Dask cluster in this process."""

import json
import os
import pathlib

import pytest

import morph
from morph import batch, cli

GRID = {"sections": 7, "angles": 16, "cap_rings": 3}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A folder with the cube and the cone as PLY files and their axis files."""
    folder = tmp_path_factory.mktemp("inputs")
    for name, shape in (("cube", morph.shapes.box()), ("cone", morph.shapes.cone())):
        shape.mesh.export(folder / f"{name}.ply")
        (folder / f"{name}_axis.json").write_text(json.dumps({"points": shape.axis.points.tolist()}))
    return folder


def write_jobs(folder, jobs, lines=False):
    path = folder / ("jobs.jsonl" if lines else "jobs.json")
    path.write_text("\n".join(json.dumps(j) for j in jobs) if lines else json.dumps(jobs))
    return path


def good_job(name, **extra):
    return {"name": name, "source": "cube.ply", "target": "cone.ply", "source_axis": "cube_axis.json",
            "target_axis": "cone_axis.json", **GRID, "frames": 3, **extra}


def files(folder):
    """``{relative path: bytes}`` of every file under ``folder``."""
    folder = pathlib.Path(folder)
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def reference_run(inputs, out, *options):
    """What ``morph run`` writes for :func:`good_job`, run in this process."""
    argv = ["--quiet", "run", str(inputs / "cube.ply"), str(inputs / "cone.ply"), "--source-axis",
            str(inputs / "cube_axis.json"), "--target-axis", str(inputs / "cone_axis.json"), "--sections", "7",
            "--angles", "16", "--cap-rings", "3", "--frames", "3", *options, "--out", str(out)]
    assert cli.main(argv) == 0
    return files(out)


def record(out):
    return {e["job"]: e for e in json.loads((out / "batch.json").read_text())["jobs"]}


def test_unknown_key_is_refused_before_anything_runs(inputs, tmp_path, capsys):
    jobs = write_jobs(inputs, [good_job("a"), {**good_job("b"), "frame": 3}], lines=True)
    assert cli.main(["batch", str(jobs), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "job 1 (b): unknown key 'frame'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


@pytest.mark.parametrize("job, said", [
    ({"frames": "many"}, "job 0 (a): argument --frames: invalid int value: 'many'"),
    ({"render": 1}, "job 0 (a): render must be true or false, got 1"),
    ({"name": "../up"}, "job 0 (../up): name must be a folder name"),
])
def test_bad_values_are_refused_naming_the_job(inputs, tmp_path, capsys, job, said):
    jobs = write_jobs(inputs, [{**good_job("a"), **job}])
    assert cli.main(["batch", str(jobs), "--out", str(tmp_path / "out")]) == 2
    assert said in capsys.readouterr().err


def test_duplicate_names_are_refused(inputs, tmp_path, capsys):
    jobs = write_jobs(inputs, [good_job("a"), good_job("a")])
    assert cli.main(["batch", str(jobs), "--out", str(tmp_path / "out")]) == 2
    assert "job 1 (a): name 'a' is also job 0's" in capsys.readouterr().err


def test_record_status_by_the_worst_exit_class(tmp_path):
    planned = [("a", ["x"]), ("b", ["y"]), ("c", ["z"])]
    r = batch.Record(str(tmp_path), planned, {})
    for name, status in (("a", 0), ("b", 0), ("c", 0)):
        r.set(name, status, "", dict(planned)[name])
    assert r.status() == 0
    r.set("b", 1, "internal error: boom", ["y"])
    assert r.status() == 1
    r.set("c", 2, "mesh file not found", ["z"])
    assert r.status() == 2 and record(tmp_path)["c"]["status"] == "input"


def test_local_batch_writes_what_morph_run_writes_records_failures_and_resumes(inputs, tmp_path):
    jobs = write_jobs(inputs, [good_job("a", features="none", format="obj"), {**good_job("late"), "source": "later.ply"}])
    out = tmp_path / "out"
    assert cli.main(["--quiet", "batch", str(jobs), "--out", str(out), "--workers", "2"]) == 2
    assert files(out / "a") == reference_run(inputs, tmp_path / "ref", "--features", "none", "--format", "obj")
    done = record(out)
    assert [done[k]["status"] for k in ("a", "late")] == ["ok", "input"]
    assert done["late"]["exit"] == 2 and "later.ply" in done["late"]["message"]
    assert "\n" not in done["late"]["message"]

    # --resume runs only the job that did not complete, once its input is there.
    (inputs / "later.ply").write_bytes((inputs / "cube.ply").read_bytes())
    stamp = os.stat(out / "a" / "frame_0000.obj").st_mtime_ns
    assert cli.main(["--quiet", "batch", str(jobs), "--out", str(out), "--resume"]) == 0
    assert os.stat(out / "a" / "frame_0000.obj").st_mtime_ns == stamp
    assert {e["status"] for e in record(out).values()} == {"ok"}
    assert sorted(os.listdir(out / "late")) == ["frame_0000.ply", "frame_0001.ply", "frame_0002.ply", "manifest.json"]
    (inputs / "later.ply").unlink()


def test_a_folder_with_a_batch_is_not_overwritten_unasked(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "batch.json").write_text("{}")
    jobs = write_jobs(inputs, [good_job("a")])
    assert cli.main(["batch", str(jobs), "--out", str(out)]) == 2
    assert "pass --resume" in capsys.readouterr().err


def test_batch_on_a_dask_cluster_writes_the_same_bytes(inputs, tmp_path):
    distributed = pytest.importorskip("distributed", reason='Dask is not installed (pip install "axismorph[dask]")')
    jobs = write_jobs(inputs, [good_job("a"), {**good_job("missing"), "target": "nowhere.ply"}])
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        status = cli.main(["--quiet", "batch", str(jobs), "--out", str(out), "--scheduler", cluster.scheduler_address])
        assert not batch._kept  # the job processes the workers kept ended with the batch
    assert status == 2
    assert files(out / "a") == reference_run(inputs, tmp_path / "ref")
    assert record(out)["missing"]["status"] == "input"


def test_no_scheduler_there_is_an_input_error(inputs, tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed", reason='Dask is not installed (pip install "axismorph[dask]")')
    monkeypatch.setattr(batch, "CONNECT_TIMEOUT", "0.5s")
    jobs = write_jobs(inputs, [good_job("a")])
    assert cli.main(["batch", str(jobs), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


def test_ctrl_c_stops_the_jobs_and_leaves_only_complete_files(inputs, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    jobs = write_jobs(inputs, [good_job("a", sections=48, angles=96, frames=400), good_job("b")])
    out = tmp_path / "out"
    root = pathlib.Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "morph", "--quiet", "batch", str(jobs), "--out", str(out),
                             "--workers", "1"], stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60
    while not (out / "a" / "frame_0000.ply").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command with --resume" in err
    assert not [p for p in out.rglob("*") if p.name.endswith((".part", ".tmp"))]
    done = record(out)
    assert done["a"]["status"] == "interrupted" and done["b"]["status"] == "not run"
    assert len(list((out / "a").glob("frame_*.ply"))) < 400


def job_argv(inputs, out, source="cube.ply"):
    """``morph run`` options of :func:`good_job` into ``out``, as a worker is given them."""
    return [str(inputs / source), str(inputs / "cone.ply"), "--source-axis", str(inputs / "cube_axis.json"),
            "--target-axis", str(inputs / "cone_axis.json"), "--sections", "7", "--angles", "16", "--cap-rings", "3",
            "--frames", "3", "--out", str(out)]


def test_a_worker_runs_job_after_job_in_one_process_as_morph_run_would(inputs, tmp_path):
    """One worker process, three jobs: a good one, one with bad input, a good one again. Each
    ends as ``morph run`` would (the second with its one line), the good ones write what
    ``morph run`` writes, and one process ran them all."""
    worker = batch._Worker(dict(os.environ), None)
    try:
        pid = worker.proc.pid
        assert worker.run(job_argv(inputs, tmp_path / "one")) == (0, "")
        status, line = worker.run(job_argv(inputs, tmp_path / "bad", source="nowhere.ply"))
        assert status == 2 and "nowhere.ply" in line and "\n" not in line and not line.startswith("morph")
        assert worker.run(job_argv(inputs, tmp_path / "two")) == (0, "")
        assert worker.alive and worker.proc.pid == pid and worker.jobs == 3
    finally:
        worker.close()
    assert not worker.alive
    reference = reference_run(inputs, tmp_path / "ref")
    assert files(tmp_path / "one") == reference and files(tmp_path / "two") == reference


def test_local_workers_are_replaced_when_they_die_and_after_their_share_of_jobs(inputs, tmp_path, monkeypatch):
    made = []
    start = batch._Worker.__init__

    def counted(self, *args):
        start(self, *args)
        made.append(self)

    monkeypatch.setattr(batch._Worker, "__init__", counted)
    monkeypatch.setattr(batch, "JOBS_PER_WORKER", 2)
    runner = batch.LocalRunner(1)
    try:
        results = [runner.submit(job_argv(inputs, tmp_path / f"job{k}")).result() for k in range(3)]
        assert results == [(0, "")] * 3 and len(made) == 2  # the first worker ended after two jobs
        made[-1].proc.kill()
        made[-1].proc.wait()
        assert made[-1].run(job_argv(inputs, tmp_path / "lost")) == (1, "its worker process ended by signal 9 "
                                                                      "before the job did")
        assert runner.submit(job_argv(inputs, tmp_path / "after")).result() == (0, "") and len(made) == 3
    finally:
        runner.close()
    assert not any(w.alive for w in made)


def test_a_job_still_running_when_its_dask_batch_closes_ends_its_process(inputs, tmp_path):
    """What a Dask worker runs: a job process kept from job to job, all ended when the batch
    closes, that of a job which began before the close too (an interrupted batch's)."""
    first = batch.run_kept(job_argv(inputs, tmp_path / "one"))
    assert first == (0, "") and len(batch._kept) == 1
    kept = next(iter(batch._kept.values()))
    assert batch.run_kept(job_argv(inputs, tmp_path / "two")) == (0, "")
    assert next(iter(batch._kept.values())) is kept and kept.jobs == 2  # the same process
    original = kept.run

    def closed_meanwhile(argv):
        batch.close_kept()  # the batch closes while this job runs
        return original(argv)

    kept.run = closed_meanwhile  # kept is still this thread's: the next job is given to it
    assert batch.run_kept(job_argv(inputs, tmp_path / "three")) == (0, "")
    assert not batch._kept and not kept.alive
    assert files(tmp_path / "three") == files(tmp_path / "one")


@pytest.mark.parametrize("job, message", [
    ({"source": None, "target": "cone.ply"}, "job 0: 'source' must be a mesh path"),
    ({"target": "cone.ply"}, "job 0: no 'source': give source and target"),
    ({"source": "cube.ply"}, "job 0: no 'target': give source and target"),
])
def test_a_job_without_both_meshes_is_refused_before_anything_runs(tmp_path, capsys, job, message):
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([job]))
    assert cli.main(["batch", str(jobs), "--out", str(tmp_path / "out"), "--workers", "1"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out" / "0").exists()
