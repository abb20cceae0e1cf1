"""Mistakes and hostile inputs found by a campaign over the command line (issue 14's tally):
each once hung, crashed with a traceback or gave a silent wrong answer.

Every case builds its tiny input here and must end in a clear error naming the input (or,
where the input is usable, in the right answer), within seconds.
"""

import os
import socket
import threading

import numpy as np
import pytest
import tifffile

from tfminfer import InputError, workers
from tfminfer.cli import main
from tfminfer.demo import run_demo
from tfminfer.fttc import traction_from_displacements
from tfminfer.io import read_segmentation, read_traction, write_traction_csv
from tfminfer.sweep import SweepSpec, run_sweep
from tfminfer.traction import TractionField, TractionWarning


def labels_file(path):
    labels = np.zeros((40, 40), dtype=np.uint16)
    labels[:, :20], labels[:, 20:] = 1, 2
    tifffile.imwrite(path, labels)
    return path


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes are POSIX")
def test_a_pipe_given_as_an_input_is_refused_without_reading_it(tmp_path, capsys):
    # Reading a FIFO blocks until something writes to it: the run hung.
    fifo = tmp_path / "fifo.tif"
    os.mkfifo(fifo)
    labels = labels_file(tmp_path / "labels.tif")
    for args in (["--labels", str(fifo), "--pixel-size", "1"],
                 ["--labels", str(fifo)],
                 ["--labels", str(labels), "--traction", str(fifo), "--pixel-size", "1"]):
        assert main(["infer", *args, "--quiet", "--out", str(tmp_path / "out")]) == 2
        assert "not a regular file" in capsys.readouterr().err


def test_an_output_that_cannot_be_made_is_named(tmp_path, capsys):
    labels = labels_file(tmp_path / "labels.tif")
    (tmp_path / "a_file").write_text("x")
    for out in (tmp_path / "a_file" / "sub", tmp_path / ("x" * 300)):
        assert main(["infer", "--labels", str(labels), "--pixel-size", "1", "--quiet",
                     "--out", str(out)]) == 2
        assert "cannot write there" in capsys.readouterr().err
    with pytest.raises(InputError, match="cannot make the demo's folder"):
        run_demo(out=tmp_path / "a_file" / "demo")


def test_a_label_tiff_whose_pages_differ_in_size_is_refused(tmp_path):
    # Only the first page was analysed, without a word.
    path = tmp_path / "pages.tif"
    with tifffile.TiffWriter(path) as tif:
        tif.write(np.ones((20, 20), np.uint16))
        tif.write(np.ones((10, 12), np.uint16))
    with pytest.raises(InputError, match=r"2 image series of shapes \(20, 20\), \(10, 12\)"):
        read_segmentation(path)
    # Pages of one shape written one at a time are the stack of the pages.
    same = tmp_path / "same.tif"
    with tifffile.TiffWriter(same) as tif:
        for k in (1, 2):
            tif.write(np.full((20, 20), k, np.uint16))
    assert read_segmentation(same).labels.shape == (2, 20, 20)


def test_infinite_tractions_are_an_error_not_missing_values(tmp_path):
    # Inf was masked like NaN: the result was that of the clean file.
    field = TractionField.from_grid(np.ones((4, 5)), np.zeros((4, 5)), element_size=2.0,
                                    length_unit="um", traction_unit="Pa")
    write_traction_csv(field, tmp_path / "t.csv")
    text = (tmp_path / "t.csv").read_text().splitlines()
    text[3] = ",".join(text[3].split(",")[:2] + ["inf", "0"])
    (tmp_path / "bad.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(InputError, match="1 infinite value"):
        read_traction(tmp_path / "bad.csv")
    # NaN still marks a missing point.
    text[3] = ",".join(text[3].split(",")[:2] + ["nan", "0"])
    (tmp_path / "nan.csv").write_text("\n".join(text) + "\n")
    assert read_traction(tmp_path / "nan.csv").mask.sum() == 19


def test_both_files_of_a_pair_make_one_frame(tmp_path, capsys):
    # `--displacements 05u.npy 05v.npy` gave two identical frames.
    rng = np.random.default_rng(0)
    np.save(tmp_path / "05u.npy", rng.normal(0, 0.1, (12, 12)))
    np.save(tmp_path / "05v.npy", rng.normal(0, 0.1, (12, 12)))
    assert main(["traction", "--displacements", str(tmp_path / "05u.npy"),
                 str(tmp_path / "05v.npy"), "--pixel-size", "0.2", "--grid-step", "4",
                 "--young", "49000", "--poisson", "0.49", "--displacement-units", "px",
                 "--weight", "0", "--quiet", "--out", str(tmp_path / "t")]) == 0
    assert sorted(p.name for p in (tmp_path / "t").glob("traction_*.csv")) == [
        "traction_0000.csv"]


def test_implausible_gels_and_fttc_results_are_named(tmp_path):
    from tfminfer.displacement import DisplacementField

    u = DisplacementField.from_grid(np.full((8, 8), 1e6), np.zeros((8, 8)), element_size=1.0,
                                    length_unit="um")
    with pytest.warns(TractionWarning, match="unit mistake"):
        traction_from_displacements(u, young=15e3, poisson=0.5, weight=0.0)
    with pytest.raises(InputError, match="not a gel"):
        traction_from_displacements(u, young=15e3, poisson=0.5, thickness=1e-30)
    # Displacements 1e6 times too large (metres read as µm, say): strains far beyond
    # linear elasticity. FTTC gave 7.5e15 Pa with a warning; now refused. A real field's
    # 5 % strain passes.
    rng = np.random.default_rng(2)
    for scale, ok in ((0.05, True), (1e6, False)):
        v = DisplacementField.from_grid(scale * rng.normal(size=(16, 16)),
                                        scale * rng.normal(size=(16, 16)), element_size=1.0,
                                        length_unit="um")
        if ok:
            traction_from_displacements(v, young=15e3, poisson=0.5, weight=0.0)
        else:
            with pytest.raises(InputError, match="unit mistake"):
                traction_from_displacements(v, young=15e3, poisson=0.5, weight=0.0)


def test_workers_must_be_a_positive_count(tmp_path):
    # `sweep --workers 0` and `-1` ran serially without a word.
    spec = SweepSpec(n_cells=16, n_steps=100, relax_steps=0, sample_every=5)
    for bad in (0, -1):
        with pytest.raises(InputError, match="workers must be a positive integer"):
            run_sweep(spec, out=tmp_path / "s.csv", workers=bad)
        with pytest.raises(InputError, match="workers must be a positive integer"):
            list(workers.run_tasks(abs, [1, 2], workers=bad))


def test_a_resume_with_other_model_options_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--cells", "30", "--steps", "20", "--save-every", "10",
                 "--out", str(out), "--quiet"]) == 0
    assert main(["simulate", "--resume", "--cells", "64", "--p0", "3.5", "--steps", "40",
                 "--out", str(out), "--quiet"]) == 2
    assert "drop --n-cells --p0" in capsys.readouterr().err
    assert main(["simulate", "--resume", "--steps", "40", "--out", str(out), "--quiet"]) == 0


def test_a_server_that_is_not_a_dask_scheduler_is_named(monkeypatch):
    pytest.importorskip("distributed")  # in the test extras
    # Something answering on the port with garbage: dask read a frame length of 3 EiB.
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]

    def answer():
        conn, _ = server.accept()
        with conn:
            conn.sendall(b"\xff" * 64)
            conn.recv(1)

    threading.Thread(target=answer, daemon=True).start()
    monkeypatch.setattr(workers, "SCHEDULER_TIMEOUT", "2s")
    with pytest.raises(InputError, match="127.0.0.1"):
        workers.connect(f"tcp://127.0.0.1:{port}")
    server.close()
