"""Movies: frames in parallel, byte for byte a serial run; killed runs resumed; bad input early.

The synthetic ``ci`` experiment (64 cells, 3 frames, tractions in Pa on a µm grid) is run
through :func:`tfminfer.pipeline.run` as a user would. Every output file is compared byte
for byte, PNG figures included, because a frame's analysis must not depend on which
worker ran it, in which order, or whether the run was interrupted.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tifffile

from tests.test_pipeline import LENGTH_UM, physical
from tfminfer import InputError, movie, pipeline, workers
from tfminfer.cli import main
from tfminfer.io import write_traction_csv
from tfminfer.pipeline import Options
from tfminfer.synthetic import experiment as ex

pytestmark = pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    exp = ex.make_experiment(ex.load_case("ci"))
    src = tmp_path_factory.mktemp("movie")
    for k, f in enumerate(exp.frames):
        write_traction_csv(physical(f.field), src / f"t{k}.csv")
    tifffile.imwrite(src / "labels.tif", np.stack([f.labels for f in exp.frames]),
                     photometric="minisblack")
    return src, exp.pixel_size * LENGTH_UM


def _run(src, px, out, **kw):
    options = kw.pop("options", None) or Options(pixel_size=px)
    return pipeline.run(labels=src / "labels.tif", traction=[src / f"t{k}.csv" for k in range(3)],
                        out=out, options=options, **kw)


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())}


def test_two_workers_and_a_resumed_run_write_the_serial_run_byte_for_byte(inputs, tmp_path,
                                                                           monkeypatch):
    src, px = inputs
    _run(src, px, tmp_path / "serial")
    serial = _files(tmp_path / "serial")
    assert {"cells.csv", "labels.tif", "metadata.json", "stress_map_0002.png"} <= set(serial)
    _run(src, px, tmp_path / "parallel", workers=2)
    assert _files(tmp_path / "parallel") == serial
    # A run that stops at frame 2 keeps frames 0 and 1; the same call again analyses
    # only frame 2 and writes the same files.
    real = pipeline._analyse_one
    seen = []

    def failing(experiment, k, options, **kw):
        seen.append(k)
        if k == 2 and seen.count(2) == 1:
            raise KeyboardInterrupt
        return real(experiment, k, options, **kw)

    monkeypatch.setattr(pipeline, "_analyse_one", failing)
    with pytest.raises(KeyboardInterrupt):
        _run(src, px, tmp_path / "resumed")
    work = tmp_path / ".resumed.run"
    assert sorted(p.name for p in work.glob("frame_*.npz")) == ["frame_00000.npz",
                                                                "frame_00001.npz"]
    assert not (tmp_path / "resumed").exists()
    _run(src, px, tmp_path / "resumed")
    assert seen == [0, 1, 2, 2]  # the point-spread width was not estimated again
    assert _files(tmp_path / "resumed") == serial
    assert not work.exists()


def _run_in_a_process(src, px, out, *, workers=1, figures=True):
    """``pipeline.run`` of the three-frame inputs in a fresh interpreter, to be killed."""
    script = (
        "import sys, pathlib; from tfminfer import pipeline; "
        "src = pathlib.Path(sys.argv[1]); "
        "pipeline.run(labels=src / 'labels.tif', "
        "traction=[src / f't{k}.csv' for k in range(3)], out=sys.argv[2], "
        "workers=int(sys.argv[4]), "
        "options=pipeline.Options(pixel_size=float(sys.argv[3]), figures=sys.argv[5] == '1'))"
    )
    return subprocess.Popen([sys.executable, "-W", "ignore", "-c", script, str(src), str(out),
                             repr(px), str(workers), "1" if figures else "0"])


def test_a_run_killed_mid_way_continues_where_it_stopped(inputs, tmp_path):
    src, px = inputs
    out = tmp_path / "killed"
    proc = _run_in_a_process(src, px, out)
    first = tmp_path / ".killed.run" / "frame_00000.npz"
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert first.exists(), "the run recorded no frame"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in (tmp_path / ".killed.run").glob("frame_*.npz"))
    assert "frame_00000.npz" in done and not out.exists()
    _run(src, px, out)
    _run(src, px, tmp_path / "whole")
    assert _files(out) == _files(tmp_path / "whole")


def test_a_resume_with_other_options_is_refused_saying_what_differs(inputs, tmp_path,
                                                                    monkeypatch):
    src, px = inputs
    real = pipeline._analyse_one

    def failing(experiment, k, options, **kw):
        if k == 1:
            raise KeyboardInterrupt
        return real(experiment, k, options, **kw)

    monkeypatch.setattr(pipeline, "_analyse_one", failing)
    with pytest.raises(KeyboardInterrupt):
        _run(src, px, tmp_path / "out")
    monkeypatch.undo()
    with pytest.raises(InputError, match=r"regularization: 'auto' then, None now.*--restart"):
        _run(src, px, tmp_path / "out", options=Options(pixel_size=px, regularization=None))
    assert (tmp_path / ".out.run" / "frame_00000.npz").exists()  # nothing was lost
    _run(src, px, tmp_path / "out", options=Options(pixel_size=px, regularization=None),
         restart=True)
    meta = (tmp_path / "out" / "metadata.json").read_text()
    assert '"regularization": null' in meta and not (tmp_path / ".out.run").exists()


def test_a_missing_traction_frame_is_refused_unless_skipped_and_recorded(inputs, tmp_path):
    src, px = inputs
    traction = [src / "t0.csv", src / "t2.csv"]  # t1.csv missing
    with pytest.raises(InputError, match=r"number\(s\) 1 are missing.*--skip-missing-frames"):
        pipeline.run(labels=src / "labels.tif", traction=traction, out=tmp_path / "a",
                     options=Options(pixel_size=px))
    assert not any(tmp_path.iterdir())  # refused before any work
    pipeline.run(labels=src / "labels.tif", traction=traction, out=tmp_path / "b",
                 options=Options(pixel_size=px, figures=False), skip_missing=True)
    cells = pd.read_csv(tmp_path / "b" / "cells.csv")
    assert sorted(set(cells["frame"])) == [0, 2]
    assert '"skipped_frames": [\n      1\n    ]' in (tmp_path / "b" / "metadata.json").read_text()
    assert tifffile.imread(tmp_path / "b" / "labels.tif").shape[0] == 2


def test_frames_of_different_shapes_are_refused_before_any_work(inputs, tmp_path, capsys):
    src, px = inputs
    folder = tmp_path / "frames"
    folder.mkdir()
    labels = tifffile.imread(src / "labels.tif")
    tifffile.imwrite(folder / "f_0.tif", labels[0])
    tifffile.imwrite(folder / "f_1.tif", labels[1][:-3])
    assert main(["run", "--images", str(folder), "--cell-diameter", "10", "--pixel-size",
                 str(px), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "f_1.tif: frame 1 is (139, 142)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]


def test_records_round_trip_the_network_and_the_field(inputs, tmp_path):
    src, px = inputs
    options = Options(pixel_size=px, psf=0.0, figures=False)
    experiment = pipeline.load_experiment(labels=src / "labels.tif",
                                          traction=[src / f"t{k}.csv" for k in range(3)],
                                          options=options)
    results = pipeline.analyse(experiment, options=options)
    rec = results.records[1]
    movie_path = tmp_path / "r.npz"
    np.savez(movie_path, **rec)
    back = movie.open_record(movie_path)
    net, res = movie.record_network(back), results.frames[1]
    for name in ("vertices", "edges", "edge_cells", "cell_offsets", "cell_ids", "edge_outside"):
        np.testing.assert_array_equal(getattr(net, name), getattr(res.network, name))
    field = movie.record_field(back)
    np.testing.assert_array_equal(field.tx, res.field.tx)
    np.testing.assert_array_equal(field.mask, res.field.mask)
    assert field.metadata == res.field.metadata
    pd.testing.assert_frame_equal(movie.record_table(back, "cells").drop(columns="track_id"),
                                  results.cells[results.cells["frame"] == 1].drop(
                                      columns="track_id").reset_index(drop=True))


def test_an_unreachable_scheduler_is_refused_before_any_work(inputs, tmp_path, monkeypatch):
    src, px = inputs
    monkeypatch.setattr(workers, "SCHEDULER_TIMEOUT", "1s")
    with pytest.raises(InputError, match="cannot reach the dask scheduler"):
        _run(src, px, tmp_path / "out", scheduler="tcp://127.0.0.1:1")
    assert not any(tmp_path.iterdir())


def test_a_local_dask_cluster_writes_the_serial_run_byte_for_byte(inputs, tmp_path):
    distributed = pytest.importorskip("distributed")  # in the test extras: runs in CI
    src, px = inputs
    options = Options(pixel_size=px, psf=0.0)
    _run(src, px, tmp_path / "serial", options=options)
    # Worker processes, not threads of this one: threads would share this process's
    # caches (the continuum std's, filled by the serial run) and hide a frame's bytes
    # depending on the process that ran it.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1,
                                  dashboard_address=":0") as cluster:
        _run(src, px, tmp_path / "dask", options=options, scheduler=cluster.scheduler_address)
        with distributed.Client(cluster) as client:
            # The workers' statistical profiler, which slowed the frames by 70 %, is off.
            callbacks = client.run(lambda dask_worker: set(dask_worker.periodic_callbacks))
    assert _files(tmp_path / "dask") == _files(tmp_path / "serial")
    assert callbacks and all("profile" not in c and "heartbeat" in c
                             for c in callbacks.values())


def _sleep_task(seconds):
    time.sleep(seconds)
    return os.getpid()


def test_local_workers_end_when_their_parent_is_killed(tmp_path):
    # Workers of a parent killed with SIGKILL were reparented and still waiting 47 s later.
    pids = tmp_path / "pids"
    script = (
        "import os, sys, time; from tfminfer import workers; "
        "from tests.test_movie import _sleep_task; "
        "import threading, psutil; "
        "it = workers.run_tasks(_sleep_task, [60, 60], workers=2); "
        "threading.Thread(target=lambda: next(it), daemon=True).start(); "
        "time.sleep(3); "
        "open(sys.argv[1], 'w').write(' '.join(str(c.pid) for c in "
        "psutil.Process().children())); time.sleep(60)"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, str(pids)],
                            cwd=Path(__file__).parent.parent)
    deadline = time.monotonic() + 60
    while not (pids.exists() and pids.read_text()) and time.monotonic() < deadline:
        time.sleep(0.1)
    children = [int(p) for p in pids.read_text().split()]
    assert children, "the pool started no worker"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    psutil = pytest.importorskip("psutil")  # with distributed, in the test extras
    gone, alive = psutil.wait_procs([psutil.Process(p) for p in children if psutil.pid_exists(p)],
                                    timeout=10)
    assert not alive, f"workers {[p.pid for p in alive]} outlived their parent"


def test_several_positions_run_as_one_job_with_a_table_across_them(inputs, tmp_path, capsys):
    src, px = inputs
    import shutil

    for name, frames in (("pos1", 3), ("pos2", 3)):
        folder = tmp_path / "dish" / name
        folder.mkdir(parents=True)
        shutil.copy(src / "labels.tif", folder / "labels.tif")
        for k in range(frames):
            shutil.copy(src / f"t{k}.csv", folder / f"t_{k:03d}.csv")
    dish = tmp_path / "dish"
    options = ["--pixel-size", repr(px), "--psf", "0", "--no-figures", "--no-continuum",
               "--quiet", "--workers", "1", "--out", str(tmp_path / "out")]
    args = ["infer", "--positions", str(dish / "pos1"), str(dish / "pos2"),
            "--labels", "{position}/labels.tif", "--traction", "{position}/t_*.csv", *options]
    assert main(args) == 0, capsys.readouterr().err
    table = pd.read_csv(tmp_path / "out" / "positions.csv")
    assert list(table["position"]) == ["pos1", "pos2"] and list(table["frames"]) == [3, 3]
    one = pd.read_csv(tmp_path / "out" / "pos1" / "tissue.csv")
    sigma = [c for c in one.columns if c.startswith("sigma_n")][0]
    assert table["sigma_n_mean_nN_per_um"][0] == pytest.approx(one[sigma].mean(), rel=1e-12)
    # The same job again finds both positions done and does not run them again.
    stamp = (tmp_path / "out" / "pos2" / "cells.csv").stat().st_mtime_ns
    assert main(args) == 0
    assert (tmp_path / "out" / "pos2" / "cells.csv").stat().st_mtime_ns == stamp
    # Other frames are another job: the positions are analysed again.
    assert main([*args, "--frames", "0", "2"]) == 0
    table = pd.read_csv(tmp_path / "out" / "positions.csv")
    assert list(table["frames"]) == [2, 2]
    assert main(["infer", "--positions", str(dish / "pos1"), "--labels",
                 str(src / "labels.tif"), "--traction", str(src / "t0.csv"), *options]) == 2
    assert "{position}" in capsys.readouterr().err


def test_a_worker_is_sent_its_own_frame_of_a_multi_frame_traction_file(inputs, tmp_path):
    import pickle

    from tfminfer.io import read_traction

    src, px = inputs
    fields = [read_traction(src / f"t{k}.csv") for k in range(3)]
    np.savez(tmp_path / "t.npz", tx=np.stack([f.tx for f in fields]),
             ty=np.stack([f.ty for f in fields]), x=fields[0].x, y=fields[0].y)
    options = Options(pixel_size=px)
    experiment = pipeline.load_experiment(labels=src / "labels.tif", traction=tmp_path / "t.npz",
                                          options=options)
    mine = movie._one_frame(experiment, 1)
    np.testing.assert_array_equal(mine.fields[1].tx, experiment.fields[1].tx)
    assert mine.fields[0] is None and mine.fields[2] is None
    assert len(pickle.dumps(mine)) < 0.5 * len(pickle.dumps(experiment))


def test_chosen_frames_are_analysed_alone_and_one_label_image_goes_with_each(inputs, tmp_path,
                                                                            capsys):
    src, px = inputs
    traction = [str(src / f"t{k}.csv") for k in range(3)]
    base = ["--pixel-size", repr(px), "--psf", "0", "--no-figures", "--no-continuum",
            "--quiet", "--workers", "1"]
    assert main(["infer", "--labels", str(src / "labels.tif"), "--traction", *traction,
                 "--frames", "1", *base, "--out", str(tmp_path / "one")]) == 0
    cells = pd.read_csv(tmp_path / "one" / "cells.csv")
    assert set(cells["frame"]) == {1}
    whole = pipeline.run(labels=src / "labels.tif", traction=traction, out=tmp_path / "all",
                         options=Options(pixel_size=px, psf=0.0, figures=False,
                                         continuum=False))
    assert whole.frames[1]["sigma_n"] == pytest.approx(
        pd.read_csv(tmp_path / "one" / "tissue.csv").filter(like="sigma_n").iloc[0, 0],
        rel=1e-12)
    # One label image with a three-frame traction series: --frame 2 pairs them.
    single = tmp_path / "single.tif"
    tifffile.imwrite(single, tifffile.imread(src / "labels.tif")[2])
    assert main(["infer", "--labels", str(single), "--traction", *traction, *base,
                 "--out", str(tmp_path / "x")]) == 2
    assert "--frames" in capsys.readouterr().err
    assert main(["infer", "--labels", str(single), "--traction", *traction, "--frame", "2",
                 *base, "--out", str(tmp_path / "two")]) == 0
    assert set(pd.read_csv(tmp_path / "two" / "cells.csv")["frame"]) == {2}
    assert main(["infer", "--labels", str(src / "labels.tif"), "--traction", *traction,
                 "--frames", "5", *base, "--out", str(tmp_path / "bad")]) == 2
    assert "0 to 2" in capsys.readouterr().err


def test_a_large_frame_estimates_the_point_spread_on_a_central_window(tmp_path, monkeypatch):
    # The scan over widths on a whole 8192^2 frame (80 000 cells) took 11 GB: one blur holds
    # for the whole field, so a window of cells gives it.
    exp = ex.make_experiment(ex.load_case("ci", n_cells=250, n_frames=1, relax_steps=300,
                                          traction_smoothing=0.25))
    frame = exp.frames[0]
    options = Options(pixel_size=exp.pixel_size)
    network, _ = pipeline._extract_frame(frame.labels, frame.field, options, image=None,
                                         source="frame")
    whole = pipeline._estimate_psf(network, frame.field, None, options)
    seen = []
    real = pipeline._estimate_psf
    monkeypatch.setattr(pipeline, "_estimate_psf",
                        lambda net, *a: seen.append(net.n_cells) or real(net, *a))
    monkeypatch.setattr(pipeline, "PSF_WINDOW_CELLS", 130)
    part = pipeline._estimate_psf_of_frame(network, frame.labels, None, frame.field, None,
                                           options, source="frame")
    assert seen and seen[0] < 0.7 * network.n_cells
    # The same blur from half the cells (true width 0.25 cell diameters = 0.282; measured
    # 0.2855 whole, 0.2830 windowed): within 5 %.
    assert part.psf == pytest.approx(whole.psf, rel=0.05)


def _records(inputs, folder, options):
    """The experiment, the records of its frames (saved nowhere yet) and the outputs
    written from them at the end, file by file."""
    src, px = inputs
    experiment = pipeline.load_experiment(labels=src / "labels.tif",
                                          traction=[src / f"t{k}.csv" for k in range(3)],
                                          options=options)
    results = pipeline.analyse(experiment, options=options)
    report = pipeline.write_results(results, folder / "end", experiment=experiment,
                                    options=options)
    return experiment, results, _files(folder / "end"), [f.name for f in report.files]


def _save_record(path, rec):
    np.savez_compressed(path, **rec)


def test_outputs_written_while_the_frames_arrive_out_of_order_are_those_written_at_the_end(
        inputs, tmp_path, monkeypatch):
    options = Options(pixel_size=inputs[1], figures=False)
    experiment, results, expected, names = _records(inputs, tmp_path, options)
    paths = [tmp_path / f"frame_{k}.npz" for k in range(3)]
    read = []  # (map, frame) as the map writers take the frames
    real = pipeline._cell_map
    monkeypatch.setattr(pipeline, "_cell_map",
                        lambda rec, name: read.append((name, int(rec["frame"]))) or real(rec, name))

    def produce(arrived):
        for k in (2, 0):
            _save_record(paths[k], results.records[k])
            arrived(k)
        # Frame 0 is written while frame 1 is still being made; frame 2, there already,
        # waits for frame 1.
        deadline = time.monotonic() + 60
        while len(read) < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sorted(read) == [(name, 0) for name in sorted(pipeline._MAPS)]
        _save_record(paths[1], results.records[1])
        arrived(1)

    report = pipeline.write_records_folder(paths, tmp_path / "streamed", experiment=experiment,
                                           options=options, psf=results.psf, produce=produce)
    assert _files(tmp_path / "streamed") == expected
    assert [f.name for f in report.files] == names
    assert [k for name, k in read if name == "pressure"] == [0, 1, 2]


def test_a_frame_the_writers_cannot_read_stops_the_run_and_leaves_no_output(inputs, tmp_path):
    options = Options(pixel_size=inputs[1], figures=False)
    experiment, results, *_ = _records(inputs, tmp_path, options)
    paths = [tmp_path / f"frame_{k}.npz" for k in range(3)]
    announced = []

    def produce(arrived):
        paths[0].write_bytes(b"not a record")
        for k in range(3):
            if k:
                _save_record(paths[k], results.records[k])
            time.sleep(0.5)  # the writers read frame 0 meanwhile
            arrived(k)
            announced.append(k)

    with pytest.raises(ValueError, match="pickled"):
        pipeline.write_records_folder(paths, tmp_path / "out", experiment=experiment,
                                      options=options, psf=results.psf, produce=produce)
    assert announced[:1] == [0] and announced != [0, 1, 2]  # stopped by the writers' error
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".out")) == []
    assert not (tmp_path / "out").exists()


def test_an_interrupted_run_stops_its_writers_and_leaves_no_output(inputs, tmp_path):
    import threading

    options = Options(pixel_size=inputs[1], figures=False)
    experiment, results, *_ = _records(inputs, tmp_path, options)
    paths = [tmp_path / f"frame_{k}.npz" for k in range(3)]

    def produce(arrived):
        _save_record(paths[0], results.records[0])
        arrived(0)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipeline.write_records_folder(paths, tmp_path / "out", experiment=experiment,
                                      options=options, psf=results.psf, produce=produce)
    assert not any(t.name.startswith("tfminfer-writer") for t in threading.enumerate())
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_labels_of_more_frames_than_a_uint16_stack_holds_are_written_at_the_end(
        inputs, tmp_path, monkeypatch):
    # 65 535 cells in a frame cannot be made here: a lower limit takes the same path.
    options = Options(pixel_size=inputs[1], figures=False, continuum=False)
    experiment, results, expected, _ = _records(inputs, tmp_path, options)
    monkeypatch.setattr(pipeline, "_UINT16_MAX", 10)
    monkeypatch.setattr(pipeline, "write_label_tiff", _counting(pipeline.write_label_tiff))
    pipeline.write_results(results, tmp_path / "late", experiment=experiment, options=options)
    assert pipeline.write_label_tiff.calls == 2  # given up after the first frame, then again
    assert _files(tmp_path / "late") == expected


def _counting(fn):
    def counted(*args, **kwargs):
        counted.calls += 1
        return fn(*args, **kwargs)

    counted.calls = 0
    return counted


def test_a_two_worker_run_killed_while_writing_resumes_to_the_same_files(inputs, tmp_path):
    src, px = inputs
    out = tmp_path / "killed"
    proc = _run_in_a_process(src, px, out, workers=2, figures=False)
    work = tmp_path / ".killed.run"
    deadline = time.monotonic() + 120
    # Killed once a frame is recorded: the outputs are being written from it.
    while (not list(work.glob("frame_*.npz")) and proc.poll() is None
           and time.monotonic() < deadline):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]
    assert list(work.glob("frame_*.npz")) and partial and not out.exists()
    options = Options(pixel_size=px, figures=False)
    _run(src, px, out, options=options, workers=2)
    _run(src, px, tmp_path / "whole", options=options)
    assert _files(out) == _files(tmp_path / "whole")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["killed", "whole"]


def _blas_threads(_):
    import scipy.linalg  # noqa: F401 - as a frame's task loads it
    from threadpoolctl import threadpool_info

    return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})


def test_local_and_dask_tasks_run_one_blas_thread_even_in_a_fresh_process(tmp_path):
    # A limit reaches only the libraries loaded when it is set: scipy's OpenBLAS, loaded by
    # the first task, ran two threads. A fresh interpreter has loaded neither BLAS.
    script = (
        "import sys; from tfminfer import workers; from tests.test_movie import _blas_threads; "
        "local = [r for _, r in workers.run_tasks(_blas_threads, [0, 1], workers=2)]; "
        "dask = workers._single_threaded_call(_blas_threads, 0); "
        "print(local, dask)"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).parent.parent,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "2"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[[1],", "[1]]", "[1]"]
