"""Quitting after using the add-on leaves a clean exit (code 0) on the running bpy.

bpy 4.2 run as a Python module tears Blender down only when the ``bpy`` module is freed, as
Python ends; a function or class Blender's C side still holds then keeps it alive through its
module's globals, and the process dies with SIGSEGV after its last line (Blender's static
SpaceType list frees Python classes after Python is gone). The whole add-on suite ended that
way: ``register()`` put the panel's redraw timer on ``bpy.app.timers``, the next test's
``read_factory_settings`` dropped it, and 4.2 kept the dropped function. A thread still in numba
at exit crashes a process too (with or without bpy). Each case is such a state in a fresh
process that then just ends: the timer (as with windows), a file load, then disabling the add-on
while a thread loads the kernels; or the background compile still running, the add-on left
registered.
"""

import json
import os
import subprocess
import sys

import pytest

from tests.helpers import ROOT

pytestmark = pytest.mark.blender

CODE = r"""
import json, sys
from types import SimpleNamespace
import bpy
import addon
from addon.core import kernels
from addon.ui import panels
from tests.helpers.recorder import Recorder

case = sys.argv[1]
if case == "loading":
    panels.has_ui = lambda: True  # as in Blender with windows: the redraw timer is registered
    kernels._stamp_matches = lambda fp=None: True  # the cache is filled: no child
else:
    kernels._stamp_matches = lambda fp=None: False  # a stale cache: the child compiles
    kernels.CHILD = "import time; time.sleep(120)"  # ... for longer than we live
addon.register()
out = {"at_enable": kernels.state()}
panels.HANDHULL_PT_main.draw(SimpleNamespace(layout=Recorder([])), bpy.context)
bpy.ops.wm.read_factory_settings(use_empty=True)  # as each add-on test starts
thread, proc = kernels.CHILD_STATE["thread"], kernels.CHILD_STATE["proc"]
out.update(
    drawn=kernels.state(),
    timer=bpy.app.timers.is_registered(panels.watch_kernels),
    thread_alive=thread is not None and thread.is_alive(),
    child=proc.pid if proc is not None and proc.poll() is None else None,
)
if case == "loading":
    addon.unregister()  # disabled while the kernels still load
    out["timer_after"] = bpy.app.timers.is_registered(panels.watch_kernels)
print(json.dumps(out), flush=True)
"""  # "compiling" ends with the add-on registered, as a script that never disables it


def _gone(pid: int) -> bool:
    """The process ``pid`` has ended (a zombie not yet reaped by init counts as ended)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(") ", 1)[1].startswith("Z")
    except FileNotFoundError:
        return True


@pytest.mark.parametrize("case", ["loading", "compiling"])
def test_exit_after_use_is_clean(case):
    r = subprocess.run(
        [sys.executable, "-c", CODE, case], cwd=ROOT, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stderr[-3000:]
    state = json.loads(r.stdout.strip().splitlines()[-1])
    if case == "loading":  # the first draw started loading; the thread ran as the process ended
        assert state["at_enable"] == "cached" and state["drawn"] == "loading" and state["timer"]
        assert state["thread_alive"] and not state["timer_after"]
        assert "waiting for the kernels to finish loading before exit" in r.stderr
    else:  # compiling: no thread yet, and headless, no redraw timer
        assert state["at_enable"] == state["drawn"] == "compiling" and not state["timer"]
        assert state["child"] is not None and _gone(state["child"])  # the child was stopped
