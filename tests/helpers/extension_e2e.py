"""Run in a subprocess by tests/addon/test_extension.py: install the built zip into a fresh Blender user
folder (HOME is a temporary folder) with the PyPI bpy and no numba/llvmlite/cv2 on sys.path,
then do the job through the installed extension's operators. Prints one JSON line.

Arguments: the zip, then the start as JSON ``{"seed", "deg", "wrist_deg", "shift_mm"}`` (the
truth's finger DOFs moved by up to +-deg, seeded, the wrist turned and moved; the test passes
tests/helpers/addon_scene.py's far start)."""

import importlib
import importlib.util
import json
import os
import sys

import numpy as np

ZIP = sys.argv[1]
START = json.loads(sys.argv[2])
MOD = "bl_ext.user_default.handhull"
out = {}
BUNDLED = ("numba", "llvmlite", "cv2", "threadpoolctl")
out["preinstalled"] = [m for m in BUNDLED if importlib.util.find_spec(m) is not None]

import bpy  # noqa: E402

r = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default", enable_on_install=True)
out["install"] = sorted(r)
out["enabled"] = MOD in bpy.context.preferences.addons and MOD in sys.modules
out["operator"] = hasattr(bpy.types, "HANDHULL_OT_estimate_frame") and bpy.ops.handhull.add_rig.poll()
out["engine_at_register"] = sorted(
    m for m in sys.modules if m.startswith(MOD + ".engine") or m in ("numba", "cv2")
)
out["prefs"] = bpy.context.preferences.addons[MOD].preferences is not None
kernels = importlib.import_module(MOD + ".addon.core.kernels")
out["kernels_at_enable"] = kernels.state()  # the background compile (a fresh user folder: compiling)

for o in list(bpy.data.objects):  # the factory scene's cube, camera and light
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.cursor.location = (0.02, 0.03, -0.01)
assert bpy.ops.handhull.add_rig(side="R") == {"FINISHED"}
assert bpy.ops.handhull.add_camera_rig(count=8, width=240, height=180) == {"FINISHED"}
posing = importlib.import_module(MOD + ".addon.convert.posing")
inputs = importlib.import_module(MOD + ".addon.convert.inputs")
keyframes = importlib.import_module(MOD + ".addon.convert.keyframes")
rigbuild = importlib.import_module(MOD + ".addon.convert.rig")
arm = inputs.rig_object(bpy.context)
rig = rigbuild.rig_from_object(arm)
q = rig.zero_pose()
rng = np.random.default_rng(11)
for k, name in enumerate(rig.dof_names):
    if k >= 6 and name.endswith("flex"):
        q[k] = np.clip(rng.uniform(5, 35), rig.dof_min[k], rig.dof_max[k])
q[3:6] = (8.0, 12.0, -10.0)
posing.apply_pose(arm, rig, q)
bpy.context.view_layer.update()
s = scene.handhull
s.masks_dir = os.path.join(os.environ["HOME"], "masks")
s.level, s.max_iter = 7, 300
assert bpy.ops.handhull.render_silhouettes() == {"FINISHED"}
init = q.copy()  # as tests/helpers/addon_scene.perturbed
init[6:] += np.random.default_rng(START["seed"]).uniform(-START["deg"], START["deg"], rig.n_dofs - 6)
init[3:6] += START["wrist_deg"]
init[:3] += START["shift_mm"]
init = np.clip(init, rig.dof_min, rig.dof_max)
posing.apply_pose(arm, rig, init)
scene.frame_set(1)
assert bpy.ops.handhull.estimate_frame() == {"FINISHED"}
est = keyframes.keyed_pose(arm, rig, 1)
out["truth"], out["init"], out["est"] = q.tolist(), init.tolist(), est.tolist()
out["outside"] = float(arm["handhull_outside"])
import numba  # noqa: E402

cv2 = sys.modules.get("cv2")
out["numba_file"] = numba.__file__
out["cv2_file"] = getattr(cv2, "__file__", None)
out["numba_cache"] = os.environ.get("NUMBA_CACHE_DIR")
out["user_dir"] = bpy.utils.extension_path_user(MOD, path="numba_cache")
out["cache_files"] = sum(len(f) for _, _, f in os.walk(out["numba_cache"] or "/nonexistent"))
threadpoolctl = sys.modules.get("threadpoolctl")
out["threadpoolctl_file"] = getattr(threadpoolctl, "__file__", "")
out["blas_threads"] = [x["num_threads"] for x in threadpoolctl.threadpool_info() if x["user_api"] == "blas"]
out["kernels_after"], out["kernels_error"] = kernels.state(), kernels.CHILD_STATE["error"]
out["stamp"] = (kernels.cache_folder() / kernels.STAMP).is_file()
print("RESULT " + json.dumps(out))
