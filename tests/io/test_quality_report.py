import zlib

import numpy as np

from romo_blender.io.quality_report import COLOURS, ROW_PX, sample_states, take_report, timeline_image, write_png


def test_states_and_report():
    present = np.ones((10, 2), bool)
    present[:2, 0] = False  # before first sighting: outside
    present[5:8, 0] = False  # a gap
    filled = np.zeros((10, 2), bool)
    filled[5, 0] = True
    conf = np.full((10, 2), 0.9)
    conf[9, 1] = 0.1
    keys = list(COLOURS)
    state = sample_states(present | filled, filled, conf)
    assert [keys[s] for s in state[:, 0]] == ["outside"] * 2 + ["measured"] * 3 + ["filled"] + \
        ["missing"] * 2 + ["measured"] * 2
    assert keys[state[9, 1]] == "unsure"
    rep = take_report(["A", "B"], present | filled, filled, conf)
    assert rep["markers"]["A"]["longest_gap_frames"] == 2
    assert rep["markers"]["A"]["filled_percent"] == 10.0 and rep["worst_markers"][0] == "A"


def test_timeline_png(tmp_path):
    present = np.ones((5000, 3), bool)
    present[100:103, 1] = False
    img = timeline_image(sample_states(present))
    assert img.shape[0] == 3 * ROW_PX and img.shape[1] <= 1600 and img.dtype == np.uint8
    # the short gap survives pooling many frames into one pixel
    assert (img[ROW_PX:2 * ROW_PX - 1] == COLOURS["missing"]).all(-1).any()
    path = tmp_path / "t.png"
    write_png(path, img)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    idat = data[data.index(b"IDAT") + 4:data.index(b"IEND") - 8]
    assert len(zlib.decompress(idat)) == img.shape[0] * (img.shape[1] * 3 + 1)
