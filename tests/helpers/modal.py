"""Stand-ins for a modal operator's instance and window manager (headless Blender has no event
loop and no window), shared by the long-job tests."""

import inspect
from types import SimpleNamespace

TIMER = SimpleNamespace(type="TIMER", value="NOTHING")
ESC = SimpleNamespace(type="ESC", value="PRESS")


class StandIn:
    """An instance of operator class ``cls`` as far as its Python methods go."""

    def __init__(self, cls):
        self._cls = cls
        self.reports = []

    def report(self, kind, message):
        self.reports.append((set(kind), message))

    def __getattr__(self, name):
        value = getattr(self._cls, name)
        return value.__get__(self) if inspect.isfunction(value) else value


class FakeWM:
    """Records timers, modal handlers and progress calls."""

    def __init__(self):
        self.timers, self.removed, self.handlers, self.progress = [], [], [], []

    def event_timer_add(self, step, window=None):
        timer = SimpleNamespace(time_step=step)
        self.timers.append(timer)
        return timer

    def event_timer_remove(self, timer):
        self.removed.append(timer)

    def modal_handler_add(self, op):
        self.handlers.append(op)
        return True

    def progress_begin(self, a, b):
        self.progress.append("begin")

    def progress_update(self, v):
        self.progress.append(v)

    def progress_end(self):
        self.progress.append("end")
