"""One module attribute replaced inside a block, restored after: how the bench's baseline
rows put back the code before a lever."""

from contextlib import contextmanager


@contextmanager
def swapped(module, name, replacement):
    before = getattr(module, name)
    setattr(module, name, replacement)
    try:
        yield
    finally:
        setattr(module, name, before)
