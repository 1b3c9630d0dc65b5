"""Long work runs in a worker thread; closing its generator (Esc) stops the worker."""

import importlib
import threading
import time

import pytest

pytestmark = pytest.mark.blender


def jobs(blender):
    return importlib.import_module("bl_ext.user_default.romo.operators.jobs")


def slow(n, progress):
    for i in range(n):
        time.sleep(0.01)
        progress(i + 1, n)
    return "done"


def test_threaded_job_reports_progress_and_returns(blender):
    gen = jobs(blender).threaded(slow, 20)
    fractions = []
    try:
        while True:
            fractions.append(next(gen)[0])
    except StopIteration as stop:
        assert stop.value == "done"
    assert fractions and all(0 <= f <= 1 for f in fractions)


def test_closing_the_job_cancels_the_worker(blender):
    started = threading.active_count()
    gen = jobs(blender).threaded(slow, 10_000)
    next(gen)
    gen.close()  # what Esc does
    assert threading.active_count() <= started  # the worker has stopped


def test_worker_errors_reach_the_caller(blender):
    from romo_blender.errors import RomoError

    def broken(progress):
        raise RomoError("no model for layout 'x'")

    mod = jobs(blender)
    with pytest.raises(Exception, match="no model"):
        list(mod.threaded(broken))
