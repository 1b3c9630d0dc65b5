"""The project's own C3D point reader (numpy only), the first reader of ``c3d_io.read_raw``.

It is also the structural check every file passes before any native reader sees
it: every count and pointer in the header and parameter section is checked
against the file's size before it is used, so no input can make it read outside
the file, allocate more than the file holds, loop or crash. The format is the
c3d.org specification: a 512-byte header, a parameter section of groups and
parameters, then frames of 4 words per point followed by analog samples.
Intel (84), DEC (85) and MIPS (86) processor types are handled.

Two kinds of refusal: ``C3DDamaged`` (the file contradicts itself: truncated,
pointers outside the file, impossible counts; no other reader is asked, since
it would only read the damage as data) and ``C3DFormatError`` (a structure this
reader does not understand; ``read_raw`` may ask the sandboxed native readers).
"""

import math

import numpy as np

BLOCK = 512
INTEL, DEC, MIPS = 84, 85, 86
# Parameter types: -1 char, 1 byte, 2 int16, 4 float32.
_TYPE_SIZE = {-1: 1, 1: 1, 2: 2, 4: 4}
# More points than any optical system tracks; a larger count is a corrupt word.
MAX_POINTS = 65535


class C3DFormatError(ValueError):
    """A structure this reader does not understand (another reader may)."""


class C3DDamaged(C3DFormatError):
    """The file contradicts itself; no reader should read it as complete."""


def _s8(byte: int) -> int:
    """A byte read as a signed int8."""
    return byte - 256 if byte > 127 else byte


def _float32(buf: bytes, proc: int, count: int = None) -> np.ndarray:
    if proc == MIPS:
        return np.frombuffer(buf, ">f4", count=-1 if count is None else count).astype(np.float32)
    if proc == DEC:
        raw = np.frombuffer(buf, np.uint8, count=-1 if count is None else 4 * count).reshape(-1, 4)
        # VAX F-float: 16-bit words swapped and an exponent bias 2 higher than IEEE.
        return raw[:, [2, 3, 0, 1]].copy().view("<f4").ravel() / 4.0
    return np.frombuffer(buf, "<f4", count=-1 if count is None else count).astype(np.float32)


def _int16(buf: bytes, proc: int, count: int = None) -> np.ndarray:
    return np.frombuffer(buf, ">i2" if proc == MIPS else "<i2", count=-1 if count is None else count)


def truncation_message(declared: int, held: int) -> str:
    """The one wording of a data section shorter than declared (errors and warnings alike)."""
    return f"truncated: header declares {declared} frames, the file holds {held}"


def _unsigned_words(header: bytes, proc: int) -> np.ndarray:
    """The header block's 16-bit words, unsigned (counts and frame numbers are, in practice)."""
    return _int16(header[:BLOCK], proc).astype(np.int64) % 65536


def _header_frames(words: np.ndarray) -> int:
    """Frames from the header's first and last frame numbers (0 when last < first)."""
    first, last = int(words[3]), int(words[4])
    return last - first + 1 if last >= first else 0


def clean_text(text: str) -> str:
    """A char parameter as other readers give it: NUL and space padding stripped."""
    return text.replace("\x00", " ").strip()


def _decode(dtype, dims, raw, proc):
    if dtype == -1:
        text = raw.decode("latin-1")
        width = dims[0] if dims else len(text)
        n = math.prod(dims[1:]) if len(dims) > 1 else 1
        return [clean_text(text[i * width:(i + 1) * width]) for i in range(n)]
    if dtype == 1:
        return np.frombuffer(raw, np.uint8).astype(np.int64)
    if dtype == 2:
        return _int16(raw, proc).astype(np.int64)
    return _float32(raw, proc)


def _parse_parameters(data: bytes, start: int, end: int, proc: int) -> dict:
    """{GROUP: {PARAM: value}}; char params become lists of stripped strings.

    Records start inside [start, end): the last parameter's "next" pointer is often
    wrong (c3d.org's SGI sample points 16 kB on), so the section end bounds the
    walk. A record's value may run past it (c3d.org's sample 18 does) but not past
    the file.
    """
    groups, names = {}, {}
    pos = start + 4
    params = []
    limit = len(data)
    while pos + 2 <= end:
        n_chars = abs(_s8(data[pos]))
        gid = _s8(data[pos + 1])
        if n_chars == 0:
            break
        p = pos + 2 + n_chars
        if p + 2 > limit:
            break
        name = clean_text(data[pos + 2:p].decode("latin-1")).upper()
        offset = int(_int16(data[p:p + 2], proc)[0])
        if gid < 0:
            names[-gid] = name
            groups.setdefault(name, {})
        elif gid > 0:
            if p + 4 > limit:
                break
            dtype, ndim = _s8(data[p + 2]), data[p + 3]
            dims = list(data[p + 4:p + 4 + ndim])
            q = p + 4 + ndim
            # No writer stores another type: a damaged byte. The parameter is left out
            # (a POINT value then comes from the header) and the walk goes on by its offset.
            if dtype in _TYPE_SIZE:
                size = _TYPE_SIZE[dtype] * math.prod(dims)  # exact integers: no overflow
                if q + size > limit:
                    raise C3DDamaged(f"parameter {name[:24]!r} runs past the end of the file: truncated or damaged")
                params.append((gid, name, dtype, dims, data[q:q + size]))
        if offset <= 0:
            break
        pos = p + offset
    for gid, name, dtype, dims, raw in params:
        group = groups.setdefault(names.get(gid, f"GROUP{gid}"), {})
        group[name] = _decode(dtype, dims, raw, proc)
    return groups


def _number(params: dict, group: str, name: str):
    """The first value of a numeric parameter, or None when absent or not numeric."""
    v = params.get(group, {}).get(name)
    if isinstance(v, np.ndarray) and v.size:
        return v.ravel()[0].item()
    return None


def _trial_frames(params: dict):
    """Vicon's TRIAL:ACTUAL_START/END_FIELD (two 16-bit words each) for takes over 65535 frames."""
    trial = params.get("TRIAL", {})
    start, end = trial.get("ACTUAL_START_FIELD"), trial.get("ACTUAL_END_FIELD")
    if not (isinstance(start, np.ndarray) and isinstance(end, np.ndarray) and start.size >= 2 and end.size >= 2):
        return None
    first = int(start[0] % 65536) + 65536 * int(start[1] % 65536)
    last = int(end[0] % 65536) + 65536 * int(end[1] % 65536)
    return last - first + 1 if last >= first else None


def _declared_frames(header_n: int, params: dict, holds: int) -> int:
    """The frame count the file claims: the header's, POINT:FRAMES (unsigned or float:
    takes past 32767 frames) or Vicon's TRIAL fields. Writers get one of them wrong
    (c3d.org's PhoeniX dance sample: header 499, POINT:FRAMES 500, 499 held), so the largest count the data
    backs is the take; when the data backs none, the file is truncated and the
    smallest claim is the one reported."""
    claims = [header_n]
    for n in (_number(params, "POINT", "FRAMES"), _trial_frames(params)):
        if n is not None and math.isfinite(n):
            claims.append(int(n) % 65536 if n < 0 else int(n))
    claims = [n for n in claims if n > 0]
    if not claims:
        return 0
    backed = [n for n in claims if n <= holds]
    return max(backed) if backed else min(claims)


def _check_positive(value, what):
    if value is None or not math.isfinite(value) or value <= 0:
        raise C3DDamaged(f"{what} is {value}, not a positive number")


def read_points(path, allow_truncated: bool = False):
    """(points [T,P,3], residuals [T,P] NaN invalid, params {GROUP: {PARAM: value}}, header dict).

    header holds first_frame, rate, processor, frames_declared and frames_read.
    A data section shorter than declared raises C3DDamaged unless allow_truncated.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    size = len(data)
    if size < BLOCK:
        raise C3DDamaged("file is truncated (shorter than one C3D block)")
    if data[1] != 0x50:
        raise C3DDamaged("not a C3D file (bad header key)")
    n_blocks = (size + BLOCK - 1) // BLOCK
    pblock = data[0]
    pstart = (pblock - 1) * BLOCK
    if pblock < 1 or pstart + 4 > size:
        raise C3DDamaged(f"parameter section points outside the file (block {pblock} of {n_blocks})")
    proc = data[pstart + 3]
    if proc not in (INTEL, DEC, MIPS):
        raise C3DFormatError(f"unknown processor type {proc}")
    uwords = _unsigned_words(data, proc)
    # The parameter section ends where the data starts (header word 9), else at its own block count.
    header_data_block = int(uwords[8])
    if header_data_block > pblock and (header_data_block - 1) * BLOCK <= size:
        pend = (header_data_block - 1) * BLOCK
    else:
        pend = min(size, pstart + max(int(data[pstart + 2]), 1) * BLOCK)
    params = _parse_parameters(data, pstart, pend, proc)

    used = _number(params, "POINT", "USED")
    n_points = int(used) if used is not None else int(uwords[1])
    if used is not None and (used < 0 or used > MAX_POINTS):
        raise C3DDamaged(f"POINT:USED is {int(used)}, not a point count")
    analog_words = int(uwords[2])
    first, last = int(uwords[3]), int(uwords[4])
    scale = _number(params, "POINT", "SCALE")
    if scale is None:
        scale = float(_float32(data[12:16], proc)[0])
    if not math.isfinite(scale) or scale == 0:
        raise C3DDamaged(f"POINT:SCALE is {scale}")
    rate = _number(params, "POINT", "RATE")
    if rate is None:
        rate = float(_float32(data[20:24], proc)[0])
    _check_positive(rate, "POINT:RATE")
    data_block = _number(params, "POINT", "DATA_START")
    data_block = int(data_block) % 65536 if data_block is not None else 0
    if data_block <= pblock:  # absent, zero or inside the parameters: the header's word
        data_block = header_data_block
    offset = (data_block - 1) * BLOCK
    if data_block <= pblock or offset >= size:
        raise C3DDamaged(f"data section points outside the file (block {data_block} of {n_blocks}): "
                         "truncated or damaged")
    is_float = scale < 0
    word = 4 if is_float else 2
    frame_bytes = (4 * n_points + analog_words) * word
    # A file of no points and no analog samples holds its frames in no bytes.
    holds = (size - offset) // frame_bytes if frame_bytes else 2 ** 31
    declared = _declared_frames(_header_frames(uwords), params, holds)
    if declared <= 0:
        raise C3DDamaged(f"header declares frames {first} to {last}: no frames")
    if holds < declared and (not allow_truncated or holds == 0):
        raise C3DDamaged(truncation_message(declared, holds))
    n_frames = min(declared, holds)
    block = data[offset:offset + n_frames * frame_bytes]
    vals = (_float32(block, proc) if is_float else _int16(block, proc).astype(np.float32))
    vals = vals.reshape(n_frames, -1)[:, :4 * n_points].reshape(n_frames, n_points, 4)
    xyz = vals[..., :3]
    fourth = vals[..., 3]
    if not is_float:
        xyz = xyz * np.float32(scale)
    # The 4th word: low byte = residual / |scale|, high byte = cameras; negative = invalid.
    res_word = np.where(np.isfinite(fourth), fourth, -1)
    res_word = np.clip(res_word, -1, 2 ** 31).astype(np.int64)  # a float file's garbage word stays finite
    invalid = res_word < 0
    residual = np.where(invalid, np.float32(np.nan), (res_word & 0xFF).astype(np.float32) * abs(scale))
    # Frame numbers are 1-based; a first frame of 0 is a writer's slip (ezc3d reads it as 1).
    header = {"first_frame": max(first, 1), "rate": float(rate), "processor": proc,
              "frames_declared": declared, "frames_read": n_frames}
    return xyz, residual, params, header


def declared_frames(path):
    """The header's frame count alone, for checking what another reader returns (None if unreadable)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(BLOCK)
            if len(head) < BLOCK or head[1] != 0x50 or head[0] < 1:
                return None
            fh.seek((head[0] - 1) * BLOCK + 3)
            proc = fh.read(1)
        n = _header_frames(_unsigned_words(head, MIPS if proc == bytes([MIPS]) else INTEL))
        return n or None
    except OSError:
        return None
