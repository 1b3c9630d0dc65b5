"""Write the bundled layouts' stored distance ranges again (tracking/pair_range_table.py).

    python tools/pair_ranges.py [LAYOUT ...]

Run it when tests/tracking/test_pair_range_table.py says a table no longer matches what the
generator draws (a change to body/subject.py or to a bundled layout's TOML).
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from romo_blender.body.layouts import available_layouts, load_layout  # noqa: E402
from romo_blender.tracking import pair_range_table  # noqa: E402


def main(argv) -> int:
    for name in argv or available_layouts():
        print(pair_range_table.write(load_layout(name)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
