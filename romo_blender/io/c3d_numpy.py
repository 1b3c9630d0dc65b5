"""A vectorised C3D point reader (numpy only), the fast path of ``c3d_io.read_raw``.

ezc3d builds its Python arrays slowly (seconds for a 5-minute take); reading
the data block with one ``np.frombuffer`` takes milliseconds. The format is
the c3d.org specification: a 512-byte header, a parameter section of groups and
parameters, then frames of 4 words per point followed by analog samples.
Intel (84), DEC (85) and MIPS (86) processor types are handled. Anything this
reader does not understand raises, and ``read_raw`` falls back to ezc3d.
"""

import numpy as np

BLOCK = 512


def _s8(byte: int) -> int:
    """A byte read as a signed int8."""
    return byte - 256 if byte > 127 else byte
INTEL, DEC, MIPS = 84, 85, 86


class C3DFormatError(ValueError):
    pass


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


def _parse_parameters(data: bytes, start: int, proc: int) -> dict:
    """{GROUP: {PARAM: value}}; char params become lists of stripped strings."""
    groups, names = {}, {}
    pos = start + 4
    end = len(data)
    params = []
    while pos + 2 <= end:
        n_chars = abs(_s8(data[pos]))
        gid = _s8(data[pos + 1])
        if n_chars == 0:
            break
        name = data[pos + 2:pos + 2 + n_chars].decode("latin-1").strip().upper()
        p = pos + 2 + n_chars
        offset = int(_int16(data[p:p + 2], proc)[0])
        nxt = p + offset if offset > 0 else end
        if gid < 0:
            names[-gid] = name
            groups.setdefault(name, {})
        elif gid > 0:
            dtype = _s8(data[p + 2])
            ndim = data[p + 3]
            dims = list(data[p + 4:p + 4 + ndim])
            q = p + 4 + ndim
            count = int(np.prod(dims)) if ndim else 1
            size = abs(dtype) * count
            raw = data[q:q + size]
            if len(raw) < size:
                raise C3DFormatError(f"parameter {name} runs past the end of the file")
            params.append((gid, name, dtype, dims, raw))
        if offset <= 0:
            break
        pos = nxt
    for gid, name, dtype, dims, raw in params:
        group = groups.setdefault(names.get(gid, f"GROUP{gid}"), {})
        if dtype == -1:
            text = raw.decode("latin-1")
            width = dims[0] if dims else len(text)
            n = int(np.prod(dims[1:])) if len(dims) > 1 else 1
            group[name] = [text[i * width:(i + 1) * width].strip() for i in range(n)]
        elif dtype == 1:
            group[name] = np.frombuffer(raw, np.uint8).astype(np.int64)
        elif dtype == 2:
            group[name] = _int16(raw, proc).astype(np.int64)
        elif dtype == 4:
            group[name] = _float32(raw, proc)
        else:
            raise C3DFormatError(f"parameter {name} has unknown type {dtype}")
    return groups


def read_points(path):
    """(points [T,P,3], residuals [T,P] NaN invalid, params {GROUP: {PARAM: value}}, header dict)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if len(data) < 2 * BLOCK:
        raise C3DFormatError("file too short")
    if data[1] != 0x50:
        raise C3DFormatError("not a C3D file (bad header key)")
    pstart = (data[0] - 1) * BLOCK
    proc = data[pstart + 3]
    if proc not in (INTEL, DEC, MIPS):
        raise C3DFormatError(f"unknown processor type {proc}")
    words = _int16(data[:BLOCK], proc)
    params = _parse_parameters(data, pstart, proc)
    point = params.get("POINT", {})
    n_points = int(point["USED"][0]) if "USED" in point else int(words[1])
    analog_words = int(words[2])
    first, last = int(words[3]), int(words[4])
    scale = float(point["SCALE"][0]) if "SCALE" in point else float(_float32(data[14:18], proc)[0])
    data_start = int(point["DATA_START"][0]) if "DATA_START" in point else int(words[8])
    rate = float(point["RATE"][0]) if "RATE" in point else float(_float32(data[20:24], proc)[0])
    is_float = scale < 0
    word = 4 if is_float else 2
    frame_bytes = (4 * n_points + analog_words) * word
    offset = (data_start - 1) * BLOCK
    if frame_bytes <= 0 or offset >= len(data):
        raise C3DFormatError("no frame data")
    n_frames = last - first + 1
    declared = point.get("FRAMES")
    if declared is not None:
        # POINT:FRAMES is unsigned in practice (takes over 32767 frames), or a float.
        d = float(declared[0])
        n_frames = max(n_frames, int(d) % 65536 if d < 0 else int(d))
    n_frames = min(n_frames, (len(data) - offset) // frame_bytes)
    if n_frames <= 0:
        raise C3DFormatError("no frames")
    block = data[offset:offset + n_frames * frame_bytes]
    vals = (_float32(block, proc) if is_float else _int16(block, proc).astype(np.float32))
    vals = vals.reshape(n_frames, -1)[:, :4 * n_points].reshape(n_frames, n_points, 4)
    xyz = vals[..., :3]
    fourth = vals[..., 3]
    if not is_float:
        xyz = xyz * np.float32(scale)
    # The 4th word: low byte = residual / |scale|, high byte = cameras; negative = invalid.
    res_word = np.where(np.isfinite(fourth), fourth, -1).astype(np.int64)
    invalid = res_word < 0
    residual = np.where(invalid, np.float32(np.nan), (res_word & 0xFF).astype(np.float32) * abs(scale))
    header = {"first_frame": first, "rate": rate, "processor": proc}
    return xyz, residual, params, header
