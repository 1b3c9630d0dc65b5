"""onnx_sessions: how the networks are run (threads, rows per call, workers) never changes
what they output."""

import os

import numpy as np
import pytest

from romo_blender import onnx_sessions as O
from romo_blender.body.layouts import load_layout
from romo_blender.labelling import networks as L
from romo_blender.synth.takes import sample_frames

PROD = load_layout("production")
HAND = L.model_paths("production", "hand")[0]
needs_models = pytest.mark.skipif(not os.path.isfile(HAND), reason="models/production_hand.onnx absent")

CONFIGS = [O.TODAY, O.DEFAULT, O.RunConfig(threads=1, batch=5, workers=1),
           O.RunConfig(threads=2, spinning=False, batch=7, workers=2)]


def _probe(B=23, P=17, seed=0):
    rng = np.random.default_rng(seed)
    pts = (rng.standard_normal((B, P, 3)) * 0.05).astype(np.float32)
    mask = np.ones((B, P), np.float32)
    mask[::3, 12:] = 0
    pts[mask == 0] = 0
    return {"points": pts, "mask": mask}


@needs_models
@pytest.mark.parametrize("config", CONFIGS)
def test_split_calls_are_bit_identical(config):
    feeds = _probe()
    want = O.session(HAND, O.TODAY).run(None, feeds)
    got = O.run(HAND, feeds, config)
    assert [g.shape for g in got] == [w.shape for w in want]
    assert all(np.array_equal(g, w) for g, w in zip(got, want))


@needs_models
def test_sessions_cached_per_file_and_threads():
    a, b = O.session(HAND, O.RunConfig(threads=1)), O.session(HAND, O.RunConfig(threads=1, batch=9))
    assert a is b  # rows per call and workers need no session of their own
    assert O.session(HAND, O.RunConfig(threads=2)) is not a


def test_current_using_and_environment(monkeypatch):
    monkeypatch.delenv("ROMO_THREADS", raising=False)
    assert O.current() == O.DEFAULT
    monkeypatch.setenv("ROMO_THREADS", "2")
    assert O.current().threads == 2 and O.current().batch == O.DEFAULT.batch
    with O.using(O.TODAY):
        assert O.current() == O.TODAY
        with O.using(CONFIGS[2]):
            assert O.current() == CONFIGS[2]
        assert O.current() == O.TODAY
    assert O.current().threads == 2


def test_session_options():
    opts = O.session_options(O.RunConfig(threads=1, spinning=False))
    assert opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"


@needs_models
def test_label_frames_same_under_every_config():
    fb = sample_frames(PROD, 40, np.random.default_rng(4), noise="grab")
    with O.using(O.TODAY):
        want = L.label_frames(fb.points, fb.mask, PROD)
    for config in CONFIGS[1:]:
        with O.using(config):
            got = L.label_frames(fb.points, fb.mask, PROD)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))


@needs_models
def test_model_dir_replaces_only_the_files_it_holds(tmp_path):
    """RunConfig.model_dir (the bench's baseline graphs): a network of that name in the folder
    is run instead of the shipped one; a name it lacks falls back to the shipped file."""
    import shutil
    body = L.model_paths("production", "body")[0]
    shutil.copy(body, tmp_path / os.path.basename(HAND))  # a stand-in under the hand's name
    swapped = O.RunConfig(threads=1, model_dir=str(tmp_path))
    feeds = _probe(P=20)
    got = O.run(HAND, feeds, swapped)
    assert got[0].shape[-1] == O.session(body, O.TODAY).run(None, feeds)[0].shape[-1] != \
        O.session(HAND, O.TODAY).run(None, feeds)[0].shape[-1]
    seg = L.model_paths("production", "seg")[0]
    assert all(np.array_equal(a, b) for a, b in zip(O.run(seg, feeds, swapped), O.session(seg, O.TODAY).run(None, feeds)))


def test_side_by_side_in_order_on_one_worker_each():
    import threading
    seen = []

    def job(k):
        seen.append((k, O.current(), threading.current_thread().name))
        return k * k

    config = O.RunConfig(threads=1, batch=8, workers=2, chunks=2)
    with O.using(config):
        assert list(O.side_by_side(job, range(7))) == [k * k for k in range(7)]
        assert O.current() == config  # the threads' own configuration stays theirs
    # six shared out on one worker each, the seventh (left over) alone on both workers
    assert {c for k, c, _ in seen if k < 6} == {O.RunConfig(threads=1, batch=8, workers=1, chunks=1)}
    assert all(name.startswith("romo_chunk") for k, _, name in seen if k < 6)
    assert seen[6][1] == config and seen[6][2] == threading.current_thread().name
    with O.using(O.RunConfig(chunks=1)):  # one at a time: in the caller's thread
        assert list(O.side_by_side(job, range(3))) == [0, 1, 4]
    assert seen[-1][2] == threading.current_thread().name


def test_side_by_side_stops_with_its_consumer():
    """A consumer that raises (an Esc in its progress) leaves no chunk started past the ones
    already running: at most ``chunks`` ahead of it."""
    started = []

    def job(k):
        started.append(k)
        return k

    with O.using(O.RunConfig(chunks=2)):
        with pytest.raises(KeyboardInterrupt):
            for k in O.side_by_side(job, range(100)):
                if k == 3:
                    raise KeyboardInterrupt
    assert max(started) <= 3 + 2 and len(started) < 10


def test_under_config_carries_the_callers_configuration_to_other_threads():
    """Work handed to a thread (the placement variants' probe fits) runs its networks as the
    caller's would, and leaves that thread's own configuration as it was."""
    from concurrent.futures import ThreadPoolExecutor
    config = O.RunConfig(threads=1, batch=8, workers=1, chunks=1)
    with O.using(config):
        job = O.under_config(lambda: O.current())
    with ThreadPoolExecutor(1) as pool:
        assert pool.submit(job).result() == config  # using() has ended; the job still has it
        assert pool.submit(O.current).result() == O.current()
    inner = O.RunConfig(threads=2)
    assert O.under_config(O.current, inner)() == inner and O.current() != inner


def test_side_by_side_queues_one_past_the_running_chunks():
    """A worker that finishes takes the next chunk while the consumer stores the last: with
    two running, a third is already handed out when the first is yielded."""
    import threading
    third = threading.Event()

    def job(k):
        if k == 2:
            third.set()
        return k

    with O.using(O.RunConfig(chunks=2)):
        it = O.side_by_side(job, range(6))
        assert next(it) == 0
        # the consumer holds chunk 0 and has not asked for more: chunk 2 runs anyway
        assert third.wait(10)
        assert list(it) == [1, 2, 3, 4, 5]


@needs_models
def test_label_capture_same_with_chunks_side_by_side():
    from romo_blender.synth.takes import generate_take
    raw = generate_take("production", n_frames=300, seed=2, noise="production").capture
    got = []
    for config in (O.RunConfig(threads=1, batch=64, workers=2, chunks=1),
                   O.RunConfig(threads=1, batch=64, workers=2, chunks=2)):
        with O.using(config):
            got.append(L.label_capture(raw, PROD, per_frame=True, chunk=64))
    for k in ("labels", "confidence", "features", "parts", "heading"):
        assert np.array_equal(getattr(got[0], k), getattr(got[1], k), equal_nan=True), k
    assert np.array_equal(got[0].scores.array(), got[1].scores.array())
