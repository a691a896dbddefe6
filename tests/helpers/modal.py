"""Stand-ins for a modal operator's instance and window manager (headless Blender has no event
loop and no window), and :func:`start_modal`, which starts a long-job operator on them; shared by
the long-job tests."""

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


def start_modal(cls, budget_s=None):
    """Start operator class ``cls``'s job modal: a :class:`StandIn` on a :class:`FakeWM`, checked
    to be running (one job, its modal handler and timer, the scene's flag). ``budget_s``: the
    runner's time per tick (0: one step a tick; None: the operator's). Returns (op, wm, job)."""
    import bpy  # noqa: TID251 (add-on test helper)

    from addon.ui.ops.base import RUNNING

    op, wm = StandIn(cls), FakeWM()
    job = op.make_job(bpy.context)
    assert op.start_modal(bpy.context, job, wm, None) == {"RUNNING_MODAL"}
    assert RUNNING == [cls.bl_idname] and wm.handlers == [op] and len(wm.timers) == 1
    assert bpy.context.scene.handhull.running
    if budget_s is not None:
        op._runner.budget_s = budget_s
    return op, wm, job
