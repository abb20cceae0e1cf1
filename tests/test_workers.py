"""The worker layer's task streams and the movie's schedule of steps around the scan.

A stream of tasks may hold its next task back (``LATER``) until a result is in; the movie
uses it to extract frames while the point-spread width is estimated on the first frame.
The byte-for-byte equality of such runs with a serial run is tested in ``test_movie``.
"""

from types import SimpleNamespace

import pandas as pd
import pytest

from tfminfer import movie
from tfminfer.pipeline import Options
from tfminfer.point_spread import PsfEstimate
from tfminfer.workers import LATER, run_tasks


def _square(x):
    return x * x


def test_a_stream_of_tasks_can_wait_for_a_result_on_local_workers():
    results = {}

    def tasks():
        yield 3
        yield 4
        while 0 not in results:  # the third task is made from the first's result
            yield LATER
        yield results[0] + 1

    for i, r in run_tasks(_square, tasks(), workers=2):
        results[i] = r
    assert results == {0: 9, 1: 16, 2: 100}


def test_a_stream_that_waits_with_nothing_running_is_refused():
    with pytest.raises(RuntimeError, match="one at a time"):
        list(run_tasks(_square, iter([2, LATER]), workers=1))
    with pytest.raises(RuntimeError, match="no task is running"):
        list(run_tasks(_square, iter([LATER]), workers=2))


def test_the_next_frames_are_extracted_while_the_first_is_scanned(tmp_path):
    n = 12
    experiment = SimpleNamespace(fields=[object()] * n, labels=[None] * n)
    options = Options(pixel_size=1.0)
    schedule = movie._Schedule(experiment, tmp_path, 0, range(n), options, None, True)
    sent = []
    steps = schedule.tasks(sent)

    def take(count):
        return [(s[0], s[2]) if s is not LATER else LATER
                for s in (next(steps) for _ in range(count))]

    ahead = movie._PRE_EXTRACTED
    assert take(ahead + 2) == ([("scan", 0)] + [("extract", k) for k in range(1, ahead + 1)]
                               + [LATER])
    assert all(s[3].psf == "auto" for s in sent)
    schedule.finished(sent[2], b"two", None, [])
    estimate = PsfEstimate(psf=0.25, weight=1e-3, at_bound=False,
                           table=pd.DataFrame({"psf": [0.25], "score": [1.0]}))
    schedule.finished(sent[0], b"zero", estimate, [])
    assert (tmp_path / "psf.json").exists()
    # The extractions in first (frame 0's, then frame 2's), whole frames while the
    # others are still being extracted, the rest once they come.
    assert take(3) == [("frame", 0), ("frame", 2), ("frame", ahead + 1)]
    assert [s[4] for s in sent[-3:]] == [b"zero", b"two", None]
    assert all(s[3].psf == 0.25 for s in sent[-3:])
    for s in sent[1:ahead + 1]:
        if s[2] != 2:
            schedule.finished(s, f"x{s[2]}".encode(), None, [])
    rest = take(n - 3)
    assert rest[:ahead - 1] == [("frame", k) for k in [1] + list(range(3, ahead + 1))]
    assert rest[ahead - 1:] == [("frame", k) for k in range(ahead + 2, n)]
    assert next(steps, None) is None
    assert not schedule.extracted


def test_a_resumed_run_with_its_estimate_recorded_analyses_whole_frames(tmp_path):
    experiment = SimpleNamespace(fields=[object()] * 3, labels=[None] * 3)
    estimate = PsfEstimate(psf=0.5, weight=1.0, at_bound=False, table=pd.DataFrame())
    schedule = movie._Schedule(experiment, tmp_path, 0, [1, 2], Options(pixel_size=1.0),
                               estimate, True)
    steps = list(schedule.tasks())
    assert [(s[0], s[2], s[3].psf, s[4]) for s in steps] == [("frame", 1, 0.5, None),
                                                             ("frame", 2, 0.5, None)]


def test_a_resumed_run_that_lost_its_estimate_scans_again_without_redoing_the_frame(tmp_path):
    # Frame 0 is recorded but psf.json is gone: the width is scanned on frame 0 again (the
    # other frames need it), its extraction is dropped and the frame not analysed again.
    experiment = SimpleNamespace(fields=[object()] * 3, labels=[None] * 3)
    schedule = movie._Schedule(experiment, tmp_path, 0, [1, 2], Options(pixel_size=1.0),
                               None, True)
    sent = []
    steps = schedule.tasks(sent)
    assert [(s[0], s[2]) for s in (next(steps), next(steps), next(steps))] == [
        ("scan", 0), ("extract", 1), ("extract", 2)]
    estimate = PsfEstimate(psf=0.25, weight=1.0, at_bound=False, table=pd.DataFrame())
    schedule.finished(sent[0], b"zero", estimate, [])
    assert schedule.steps(sent[0]) == 1 and 0 not in schedule.extracted
    for s in sent[1:]:
        schedule.finished(s, b"x", None, [])
    rest = list(steps)
    assert [(s[0], s[2], s[4]) for s in rest] == [("frame", 1, b"x"), ("frame", 2, b"x")]
