"""onnxruntime sessions and calls for the labelling and solving networks, below every stage.

How a network is run is one value, ``RunConfig``: onnxruntime's intra-op threads per
session, whether those threads spin while they wait, the rows (frames) per ``run`` call
and how many Python threads run those calls side by side (each on its own slice of the
batch; onnxruntime releases the GIL), and how many chunks of a take the labelling runs side
by side (``side_by_side``: each chunk on one worker, so one chunk's numpy work runs beside
the other's networks). A call's rows are independent, so splitting a
batch gives the same outputs bit for bit (tests/test_onnx_sessions.py checks it on the
shipped models). ``current()`` is the configuration in force: ``DEFAULT`` with the
environment's ``ROMO_THREADS`` (onnxruntime threads, 0 = its own choice) applied; the
bench swaps configurations with ``using(config)`` to time each against today's path
in one process.
"""

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Dict, List, Optional

import numpy as np


@dataclass(frozen=True)
class RunConfig:
    threads: int = 1  # onnxruntime intra-op threads per session (0: onnxruntime's choice)
    spinning: bool = True  # onnxruntime's threads spin while they wait for work
    batch: int = 0  # rows per run call (0: the whole batch in one call)
    workers: int = 1  # Python threads running a batch's calls side by side
    chunks: int = 1  # chunks of a take labelled side by side (side_by_side), each on one worker
    # a folder whose networks replace the shipped ones (models/, not its variants) of the same
    # file name where it has one (the bench's baseline: graphs exported before a change of the same weights)
    model_dir: Optional[str] = None


# What the code did before issue 21: onnxruntime's own thread count (2 on the 2-core
# machine), spinning, one call per 256-frame chunk. The bench times it beside DEFAULT.
TODAY = RunConfig(threads=0, spinning=True, batch=0, workers=1)
# Two labelling chunks side by side (one's numpy work beside the other's networks) made the
# bench take's per-frame labelling 1.07-1.11x faster than two workers on one chunk's calls
# (alternated in one process), bit for bit
DEFAULT = RunConfig(threads=1, spinning=False, batch=64, workers=2, chunks=2)

_override: Optional[RunConfig] = None
_THREAD = threading.local()  # a side_by_side thread's own configuration
_SESSIONS: Dict[tuple, object] = {}
_LOCK = threading.Lock()


def current() -> RunConfig:
    """The configuration in force: a side_by_side thread's, else the one ``using`` set, else
    DEFAULT with ROMO_THREADS."""
    own = getattr(_THREAD, "config", None)
    if own is not None:
        return own
    if _override is not None:
        return _override
    env = os.environ.get("ROMO_THREADS")
    return replace(DEFAULT, threads=int(env)) if env not in (None, "") else DEFAULT


@contextmanager
def using(config: RunConfig):
    """Run the networks with ``config`` inside the block (the bench's levers)."""
    global _override
    before, _override = _override, config
    try:
        yield config
    finally:
        _override = before


def session_options(config: RunConfig):
    import onnxruntime as ort
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(config.threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    if not config.spinning:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return opts


def _shipped(path: str) -> bool:
    """Whether ``path`` is a shipped network (not a placement variant's of the same file name)."""
    from .constants import MODEL_DIR
    return os.path.dirname(os.path.abspath(path)) == os.path.abspath(MODEL_DIR)


def session(path: str, config: Optional[RunConfig] = None):
    """The onnxruntime session of ``path`` for ``config`` (default: current()); cached."""
    config = config or current()
    if config.model_dir is not None and _shipped(path) and \
            os.path.isfile(os.path.join(config.model_dir, os.path.basename(path))):
        path = os.path.join(config.model_dir, os.path.basename(path))
    key = (os.path.abspath(path), config.threads, config.spinning)
    with _LOCK:
        sess = _SESSIONS.get(key)
        if sess is None:
            import onnxruntime as ort
            sess = ort.InferenceSession(path, sess_options=session_options(config),
                                        providers=["CPUExecutionProvider"])
            _SESSIONS[key] = sess
    return sess


def run(model, feeds: Dict[str, np.ndarray], config: Optional[RunConfig] = None) -> List[np.ndarray]:
    """The outputs of ``model`` (an ONNX path, or anything with onnxruntime's ``run``) for
    ``feeds`` (arrays with the batch first), run as ``config`` says: slices of
    ``config.batch`` rows, on ``config.workers`` threads, concatenated."""
    config = config or current()
    sess = model if hasattr(model, "run") else session(model, config)
    n = len(next(iter(feeds.values())))
    step = config.batch if 0 < config.batch < n else n
    starts = range(0, n, step)
    if len(starts) == 1:
        return sess.run(None, feeds)

    def call(a):
        return sess.run(None, {k: v[a:a + step] for k, v in feeds.items()})

    if config.workers > 1:  # threads of this call only: none outlives it (an Esc in Blender
        # stops the labelling worker and leaves no thread behind)
        with ThreadPoolExecutor(min(config.workers, len(starts)), thread_name_prefix="romo_onnx") as pool:
            parts = list(pool.map(call, starts))
    else:
        parts = [call(a) for a in starts]
    return [np.concatenate([p[i] for p in parts]) for i in range(len(parts[0]))]


def under_config(fn, config: Optional[RunConfig] = None):
    """``fn`` run, on whichever thread calls it, with its networks run as ``config`` (default:
    the configuration in force where this is called), so work handed to other threads runs
    as the caller's would."""
    config = config or current()

    def run_under(*a, **kw):
        before = getattr(_THREAD, "config", None)
        _THREAD.config = config
        try:
            return fn(*a, **kw)
        finally:
            _THREAD.config = before
    return run_under


# chunks queued beyond the running ones: a worker that finishes takes the next at once instead
# of waiting while the consumer stores the last (per-frame labelling 2-4 % faster, issue 21)
QUEUED = 1


def side_by_side(fn, items):
    """fn(item) for each of ``items``, yielded in order, ``current().chunks`` of them running
    at a time on threads of their own, each running its networks on one worker (so one chunk's
    numpy work overlaps the other's onnxruntime calls). Items left over once the rest are
    shared out evenly (the last of an odd count) run one at a time on every worker. At most
    ``chunks`` run and QUEUED more wait ahead of the consumer: a consumer that stops (an Esc
    raised in its progress) leaves no thread running past the chunks already started."""
    config = current()
    items = list(items)
    alone = len(items) % config.chunks if config.chunks > 1 else len(items)
    shared, rest = items[:len(items) - alone], items[len(items) - alone:]
    if shared:
        job = under_config(fn, replace(config, workers=1, chunks=1))

        from collections import deque
        with ThreadPoolExecutor(config.chunks, thread_name_prefix="romo_chunk") as pool:
            pending = deque()
            try:
                for item in shared:
                    pending.append(pool.submit(job, item))
                    if len(pending) > config.chunks - 1 + QUEUED:
                        yield pending.popleft().result()
                while pending:
                    yield pending.popleft().result()
            finally:
                for f in pending:
                    f.cancel()
    for item in rest:
        yield fn(item)
