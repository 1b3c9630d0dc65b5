"""Side-by-side numpy work on threads: large numpy calls (sorts, gathers, conversions)
release the GIL, so independent blocks of one array run on both cores of the machine."""

from concurrent.futures import ThreadPoolExecutor


def map_threads(fn, items, threads: int) -> list:
    """[fn(item) for item in items], on up to ``threads`` threads when there is more than one
    item (results in the items' order)."""
    items = list(items)
    if threads > 1 and len(items) > 1:
        with ThreadPoolExecutor(min(threads, len(items))) as pool:
            return list(pool.map(fn, items))
    return [fn(item) for item in items]
