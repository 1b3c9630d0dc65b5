"""Damaged copies of C3D files, and what reading each one does.

Artists' files come from network shares, USB sticks and half-finished copies. A
mutant is a seed file with one kind of damage; ``run_mutant`` reads it in a child
process (as ``inspect`` does: read, convert, summarise) so that a crash or a hang is
an outcome to count, not the end of the run. Outcomes: ``ok`` (it reads), ``error``
(one ``FILE: reason`` line), ``crash`` (killed by a signal), ``hang`` (past the time
limit) and ``traceback`` (any other exception, or an error message that is not one
line naming the file).
"""

import glob
import multiprocessing
import os
import random
import time
from collections import Counter, defaultdict

BLOCK = 512
KINDS = ("truncate", "bitflip", "header", "params", "zero_block", "dup_block")
OUTCOMES = ("ok", "error", "crash", "hang", "traceback")
PROBLEMS = OUTCOMES[2:]  # what the fuzz is looking for
# Values that break naive readers: zero, negative, the int16 extremes, one block.
_EXTREMES = (0, 1, -1, 2, 255, 256, 512, 32767, -32768, 65535)


def seed_files(folder) -> list:
    files = sorted(glob.glob(os.path.join(os.fspath(folder), "**", "*.c3d"), recursive=True)
                   + glob.glob(os.path.join(os.fspath(folder), "**", "*.C3D"), recursive=True))
    return [f for f in dict.fromkeys(files) if os.path.getsize(f) >= 2 * BLOCK]


def _word(rng: random.Random) -> bytes:
    v = rng.choice(_EXTREMES) if rng.random() < 0.6 else rng.randrange(-32768, 32768)
    return (v % 65536).to_bytes(2, "little")


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    """One damaged copy of ``data`` (a whole C3D file's bytes)."""
    buf = bytearray(data)
    n = len(buf)
    pstart = max(buf[0] - 1, 1) * BLOCK if n > BLOCK else 0
    if kind == "truncate":
        cut = rng.choice([rng.randrange(0, n), rng.randrange(max(n - 4 * BLOCK, 0), n),
                          BLOCK * rng.randrange(1, max(n // BLOCK, 2))])
        return bytes(buf[:cut])
    if kind == "bitflip":
        for _ in range(rng.randint(1, 16)):
            i = rng.randrange(n)
            buf[i] ^= 1 << rng.randrange(8)
    elif kind == "header":
        for _ in range(rng.randint(1, 3)):
            w = rng.randrange(0, 12) if rng.random() < 0.8 else rng.randrange(0, BLOCK // 2)
            buf[2 * w:2 * w + 2] = _word(rng)
    elif kind == "params":
        end = min(n, pstart + 4 * BLOCK)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(pstart, end) if end > pstart else rng.randrange(n)
            buf[i] = rng.choice((0, 255, 127, 128)) if rng.random() < 0.5 else rng.randrange(256)
    elif kind == "zero_block":
        b = rng.randrange(max(n // BLOCK, 1))
        buf[b * BLOCK:(b + 1) * BLOCK] = bytes(len(buf[b * BLOCK:(b + 1) * BLOCK]))
    elif kind == "dup_block":
        blocks = max(n // BLOCK, 1)
        src, dst = rng.randrange(blocks), rng.randrange(blocks)
        chunk = bytes(buf[src * BLOCK:(src + 1) * BLOCK])
        if rng.random() < 0.5:
            buf[dst * BLOCK:dst * BLOCK + len(chunk)] = chunk  # overwrite
        else:
            buf[dst * BLOCK:dst * BLOCK] = chunk  # insert: everything after moves a block
    else:
        raise ValueError(f"unknown mutation kind {kind!r}")
    return bytes(buf)


def _read_like_inspect(path, conn, reader_timeout):
    """Child: read the file and compute what ``inspect`` shows of it; send (outcome, detail) back."""
    from ..errors import RomoError
    from ..io import c3d_native
    from ..io.c3d_io import read_c3d
    from ..io.capture import duplicate_columns

    c3d_native.CHILD_TIMEOUT_S = reader_timeout  # the fallbacks must give up before the fuzz does
    try:
        cap = read_c3d(path)
        cap.missing_fraction(), cap.duration_s, duplicate_columns(cap)
        result = ("ok", "")
    except RomoError as exc:
        msg = str(exc)
        clean = msg.startswith(path) and "\n" not in msg and len(msg) < 400
        result = ("error" if clean else "traceback", msg[:400])
    except BaseException as exc:  # what the fuzz is looking for
        import traceback
        result = ("traceback", "".join(traceback.format_exception_only(type(exc), exc)).strip()[:400])
    conn.send(result)
    conn.close()


def _context():
    """Children forked from a single-threaded server with the readers already imported:
    a plain fork from this process (whose threads run the other mutants) could copy a
    lock another thread holds, and the child would wait for it forever (one 'hang' in
    10,000 mutants, on a file that reads in 0.1 s)."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["romo_blender.io.c3d_io", "romo_blender.io.capture", __name__])
    return ctx


def run_mutant(path, timeout: float = 20.0):
    """(outcome, detail, seconds) of reading one file in a child process."""
    ctx = _context()
    parent, child = ctx.Pipe(duplex=False)
    t = time.perf_counter()
    proc = ctx.Process(target=_read_like_inspect, args=(os.fspath(path), child, timeout / 4))
    proc.start()
    child.close()
    result = None
    if parent.poll(timeout):
        try:
            result = parent.recv()
        except EOFError:
            result = None
    proc.join(max(timeout - (time.perf_counter() - t), 1.0))
    if proc.is_alive():
        proc.kill()
        proc.join()
        return "hang", f"no answer in {timeout:g} s", time.perf_counter() - t
    parent.close()
    if result is None:
        code = proc.exitcode
        kind = "crash" if code is not None and code < 0 else "traceback"
        return kind, f"child exit {code}", time.perf_counter() - t
    return result[0], result[1], time.perf_counter() - t


def fuzz(seed_dir, n: int, seed: int = 0, timeout: float = 20.0, workdir=None, keep_dir=None,
         kinds=KINDS, jobs: int = 1, progress=None) -> dict:
    """Read ``n`` mutants of the files under ``seed_dir``; a JSON-ready summary."""
    import shutil
    import tempfile
    from concurrent.futures import ThreadPoolExecutor

    seeds = seed_files(seed_dir)
    if not seeds:
        from ..errors import RomoError
        raise RomoError("no .c3d files of at least 1 kB to mutate", seed_dir)
    rng = random.Random(seed)
    work = tempfile.mkdtemp(prefix="romo_fuzz_", dir=workdir)
    cache = {}
    counts, by_kind, problems, slow = Counter(), defaultdict(Counter), [], []
    t0 = time.perf_counter()

    def one(i):
        r = random.Random(rng_seeds[i])
        src = r.choice(seeds)
        kind = r.choice(kinds)
        if src not in cache:
            with open(src, "rb") as fh:
                cache[src] = fh.read()
        mutant = os.path.join(work, f"m{i:06d}_{kind}.c3d")
        with open(mutant, "wb") as fh:
            fh.write(mutate(cache[src], kind, r))
        outcome, detail, secs = run_mutant(mutant, timeout)
        if outcome in PROBLEMS and keep_dir:
            os.makedirs(keep_dir, exist_ok=True)
            shutil.copy(mutant, os.path.join(keep_dir, os.path.basename(mutant)))
        os.remove(mutant)
        return i, os.path.relpath(src, seed_dir), kind, outcome, detail, secs

    rng_seeds = [rng.randrange(2 ** 63) for _ in range(n)]
    try:
        with ThreadPoolExecutor(max_workers=max(jobs, 1)) as pool:
            for done, (i, src, kind, outcome, detail, secs) in enumerate(pool.map(one, range(n)), 1):
                counts[outcome] += 1
                by_kind[kind][outcome] += 1
                slow.append((secs, src, kind))
                if outcome in PROBLEMS:
                    problems.append({"mutant": i, "seed_file": src, "kind": kind, "outcome": outcome,
                                     "detail": detail})
                if progress:
                    progress(done, n, counts)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    slow.sort(reverse=True)
    return {
        "seed_dir": os.fspath(seed_dir), "seed_files": len(seeds), "mutants": n, "seed": seed,
        "timeout_s": timeout, "outcomes": {k: counts.get(k, 0) for k in OUTCOMES},
        "by_kind": {k: {o: by_kind[k].get(o, 0) for o in OUTCOMES} for k in kinds},
        "slowest_s": [{"seconds": round(s, 2), "seed_file": f, "kind": k} for s, f, k in slow[:5]],
        "problems": problems[:50], "seconds": round(time.perf_counter() - t0, 1),
    }
