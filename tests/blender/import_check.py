"""Import a BVH or glTF/GLB file into Blender and print what Blender made of it, as one JSON line.

Run headless:
    blender -b --factory-startup --python tests/blender/import_check.py -- \
        (--bvh FILE | --gltf FILE) [--fps FPS] [--bone NAME --frame F]...

Prints a line `IMPORT_CHECK {json}` with: bone names and count, the action's frame range and number of
keyframes, the scene frame range and fps, and for each requested (bone, frame) the bone's world head
position in Blender units and axes (Z up), evaluated with scene.frame_set(frame).

BVH import: native rotation order, global_scale 1 (Blender units = the file's centimetres), the
importer's default axis conversion (axis_forward='-Z', axis_up='Y': BVH Y-up to Blender Z-up), first
BVH frame at scene frame 1, scene fps and duration updated from the file.
glTF import: Blender's importer converts Y-up metres to Z-up metres itself; --fps sets the scene frame
rate first so that a key at time t lands on scene frame t * fps (Blender 3.4 adds no offset: key 0 is
frame 0).
"""

import argparse
import builtins
import json
import sys

# Shims for Debian's Blender 3.4 running on Python 3.11 / numpy >= 1.24: its importers still open
# files with mode "rU" (removed in 3.11) and use numpy.bool (removed in 1.24).
_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):
    if isinstance(mode, str) and "U" in mode:
        mode = mode.replace("U", "") or "r"
    return _open(file, mode, *args, **kwargs)


builtins.open = _open_without_u
import numpy  # noqa: E402

if not hasattr(numpy, "bool"):
    numpy.bool = bool

import bpy  # noqa: E402


def main():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="import_check.py")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--bvh")
    src.add_argument("--gltf")
    ap.add_argument("--fps", type=float, help="scene frame rate to set before a glTF import")
    ap.add_argument("--bone", action="append", default=[])
    ap.add_argument("--frame", action="append", type=int, default=[])
    args = ap.parse_args(argv)
    if len(args.bone) != len(args.frame):
        ap.error("give one --frame per --bone")

    # Start from an empty scene (factory startup has a cube, a camera and a light).
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if args.bvh:
        res = bpy.ops.import_anim.bvh(
            filepath=args.bvh,
            target="ARMATURE",
            global_scale=1.0,
            frame_start=1,
            use_fps_scale=False,
            update_scene_fps=True,
            update_scene_duration=True,
            rotate_mode="NATIVE",
            axis_forward="-Z",
            axis_up="Y",
        )
    else:
        if args.fps:
            scene.render.fps = int(round(args.fps))
            scene.render.fps_base = scene.render.fps / args.fps
        res = bpy.ops.import_scene.gltf(filepath=args.gltf)
    if "FINISHED" not in res:
        raise SystemExit(f"import failed: {res}")

    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise SystemExit(f"expected one armature, found {len(arms)}")
    arm = arms[0]
    action = arm.animation_data.action if arm.animation_data else None
    out = {
        "bone_names": [b.name for b in arm.data.bones],
        "bone_count": len(arm.data.bones),
        "scene_fps": scene.render.fps / scene.render.fps_base,
        "scene_frame_start": scene.frame_start,
        "scene_frame_end": scene.frame_end,
    }
    if action:
        keys = sorted({round(k.co[0], 3) for fc in action.fcurves for k in fc.keyframe_points})
        out["action_frame_range"] = list(action.frame_range)
        out["action_key_count"] = len(keys)
    positions = []
    for name, frame in zip(args.bone, args.frame):
        scene.frame_set(frame)
        pb = arm.pose.bones.get(name)
        if pb is None:
            raise SystemExit(f"no bone named {name!r}")
        head = arm.matrix_world @ pb.head
        positions.append({"bone": name, "frame": frame, "head": list(head)})
    out["positions"] = positions
    print("IMPORT_CHECK " + json.dumps(out), flush=True)


main()
