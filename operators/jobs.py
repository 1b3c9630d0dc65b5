"""Long work (label, solve, bake) with a progress bar, status text and ESC to cancel.

An operator using ``JobOperator`` provides:
  - ``job(context)``: a generator over the core computation, yielding
    ``(fraction, text)`` and returning its result; it must not touch Blender data;
  - ``apply(context, result)``: creates the Blender data in one go.
Because Blender data is written only in ``apply``, a cancelled run leaves the
scene exactly as it was. In background mode (timers never fire) and from
scripts (``execute``) the same generator runs to the end synchronously.
"""

import time

import bpy

from ..romo_blender.errors import RomoError

SLICE_S = 0.05  # work per timer tick: keeps the UI responsive


class JobOperator:
    bl_options = {"REGISTER", "UNDO"}

    _timer = None
    _gen = None

    def job(self, context):  # pragma: no cover - overridden
        raise NotImplementedError
        yield

    def apply(self, context, result):  # pragma: no cover - overridden
        raise NotImplementedError

    def prepare(self, context):
        """Checks before any work; raise RomoError with a message for the user."""

    # -- synchronous path (scripts, background mode)
    def execute(self, context):
        try:
            self.prepare(context)
            gen = self.job(context)
            wm = context.window_manager
            wm.progress_begin(0, 1000)
            try:
                result = _drain(gen, lambda f, _t: wm.progress_update(int(1000 * f)))
            finally:
                wm.progress_end()
            return self._finish(context, result)
        except RomoError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}

    # -- modal path (the UI)
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self.prepare(context)
        except RomoError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._gen = self.job(context)
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._gen.close()
            self._cleanup(context)
            self.report({"WARNING"}, f"{self.bl_label}: cancelled, nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        end = time.perf_counter() + SLICE_S
        try:
            while time.perf_counter() < end:
                fraction, text = next(self._gen)
                context.window_manager.progress_update(int(1000 * fraction))
                context.workspace.status_text_set(f"{self.bl_label}: {text} (Esc to cancel)")
        except StopIteration as stop:
            self._cleanup(context)
            try:
                return self._finish(context, stop.value)
            except RomoError as exc:
                self.report({"ERROR"}, str(exc))
                return {"CANCELLED"}
        except RomoError as exc:
            self._cleanup(context)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace:
            context.workspace.status_text_set(None)

    def _finish(self, context, result):
        message = self.apply(context, result)
        if message:
            self.report({"INFO"}, message)
        return {"FINISHED"}


def _drain(gen, on_progress):
    try:
        while True:
            on_progress(*next(gen))
    except StopIteration as stop:
        return stop.value


class JobCancelled(Exception):
    """Raised inside a worker's progress callback once the user pressed Esc."""


def threaded(fn, *args, **kwargs):
    """A job generator running ``fn(*args, progress=..., **kwargs)`` in a worker thread.

    numpy and onnxruntime release the GIL, so the UI stays live. ``fn`` reports
    ``progress(done, total)``; closing the generator (Esc) makes the next progress
    call raise JobCancelled in the worker, and we wait for it to stop.
    """
    import threading

    state = {"done": 0, "total": 1, "result": None, "error": None}
    cancel = threading.Event()

    def progress(done, total):
        state["done"], state["total"] = done, max(total, 1)
        if cancel.is_set():
            raise JobCancelled()

    def work():
        try:
            state["result"] = fn(*args, progress=progress, **kwargs)
        except BaseException as exc:  # handed to the main thread below
            state["error"] = exc

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.02)
            yield state["done"] / state["total"], f"{state['done']} / {state['total']}"
    finally:
        cancel.set()
        worker.join()
    if state["error"] is not None:
        raise state["error"]
    return state["result"]
