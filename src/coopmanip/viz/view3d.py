"""A self-contained, offline, playable 3-D view of a result: ``view3d.html``.

The page is meshcat's three.js viewer bundle (``meshcat/viewer/dist/main.min.js``
from the PyPI ``meshcat`` package, inlined) plus the scene as meshcat commands
(``set_object`` / ``set_transform`` / ``set_animation``, msgpack, base64),
replayed by ``viewer.handle_command_bytearray`` exactly as meshcat's own static
export does, but built here without meshcat's ZMQ server (no process, no port).

Shown: the arms' URDF visual shapes (:func:`~coopmanip.models.visual.arm_visuals`; a
mesh that several arms share is in the page once, copied by the page's script),
the object (a box of its size, a 2 cm sphere without one) and the desired pose
as a translucent green ghost, animated over at most ``max_frames`` logged
samples (the nearest logged sample, no interpolation between them beyond
three.js's keyframe blending). The viewer's "Animation" folder (open the
controls, top right) has play / pause / reset and the time slider (scrubbing);
time is in simulated seconds. A run that stopped (a funnel left, a non-finite
state: :func:`~coopmanip.viz.markers.marker_kind`) shows a translucent red box
around the object from its stop on, as ``coopmanip animate`` turns it red; the
page's caption lists the stops and failures with their times.
"""

from __future__ import annotations

import base64
import html
import importlib.resources
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin

from ..conventions import matrix_from_quat
from ..io.outputs import atomic_write
from ..io.results import Event, SimulationResult
from ..models.visual import VisualShape, arm_visuals
from ..sim.plant import PlantModel
from .markers import marker_kind, marker_text

__all__ = ["view3d_html", "write_view3d", "MAX_FRAMES"]

MAX_FRAMES = 300
OBJECT_COLOR = 0x3070D0
GHOST_COLOR = 0x20C040
STOP_COLOR = 0xE01A1A  # coopmanip animate's STOP_RGBA
#: The page's own command: draw at ``path`` a copy of the object set at ``from`` (a shared mesh).
CLONE = "coopmanip_clone"


def _meshcat() -> None:
    """Import meshcat without its one import-time DeprecationWarning (its ZMQ server module,
    imported by the package, uses pyzmq's old eventloop name; the server is not used here)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat  # noqa: F401


def _bundle() -> str:
    _meshcat()
    path = importlib.resources.files("meshcat") / "viewer" / "dist" / "main.min.js"
    return path.read_text(encoding="utf-8")


def _hex(rgba: np.ndarray) -> int:
    r, g, b = (int(round(255 * float(np.clip(c, 0, 1)))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _geometry(s: VisualShape):  # returns (meshcat geometry, extra transform of the geometry)
    import meshcat.geometry as g

    extra = np.eye(4)
    if s.kind == "mesh":
        assert s.vertices is not None and s.faces is not None
        return g.TriangularMeshGeometry(s.vertices.astype(np.float32), s.faces.astype(np.uint32)), extra
    if s.kind == "box":
        return g.Box(list(2.0 * s.size)), extra
    if s.kind == "sphere":
        return g.Sphere(float(s.size[0])), extra
    # cylinder / capsule (drawn as a cylinder of the capsule's total length): URDF along z, three.js along y
    extra[:3, :3] = pin.utils.rotate("x", np.pi / 2)
    length = 2.0 * float(s.size[1]) + (2.0 * float(s.size[0]) if s.kind == "capsule" else 0.0)
    return g.Cylinder(length, float(s.size[0])), extra


def _frames(result: SimulationResult, max_frames: int) -> np.ndarray:
    n = len(result.time)
    if n <= max_frames:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_frames)).astype(int))


def _arm_commands(plant: PlantModel, root, cmds: list[dict]) -> list[tuple[str, int, int, np.ndarray]]:
    """Append every arm's visual shapes to ``cmds`` (each URDF mesh carried once, cloned for the
    other arms); returns the moving ones: ``(path, arm, joint id, placement in the joint)``."""
    import meshcat.geometry as g
    from meshcat.commands import SetObject, SetTransform

    moving: list[tuple[str, int, int, np.ndarray]] = []  # (path, arm, joint id, placement)
    first: dict[tuple, str] = {}  # a mesh (its arrays and colour) -> the path that carries it
    for i, arm in enumerate(plant.arms):
        for j, s in enumerate(arm_visuals(arm)):
            path = root.append(f"arm{i}").append(f"{j}_{s.name}")
            shape = path.append("shape").lower()  # as set_object names it: "/coopmanip/arm0/..."
            # Arms of one URDF share their mesh arrays (models.visual): the page carries each mesh
            # once and the viewer copies it (the "clone" command of view3d_html's script).
            key = (id(s.vertices), id(s.faces), tuple(np.round(s.rgba, 6))) if s.kind == "mesh" else None
            if key is not None and key in first:
                cmds.append({"type": CLONE, "from": first[key], "path": shape})
                extra = np.eye(4)  # (a mesh is placed as it is)
            else:
                geom, extra = _geometry(s)
                opacity = float(s.rgba[3])
                mat = g.MeshLambertMaterial(color=_hex(s.rgba), opacity=opacity, transparent=opacity < 1)
                cmds.append(SetObject(geom, mat, path.append("shape")).lower())
                if key is not None:
                    first[key] = shape
            cmds.append(SetTransform(extra, path.append("shape")).lower())
            M = s.placement.homogeneous
            if s.joint == "":
                cmds.append(SetTransform(M, path).lower())
            else:
                moving.append(("/".join(path.entries), i, arm.model.getJointId(s.joint), M))
    return moving


def _commands(plant: PlantModel, result: SimulationResult, max_frames: int) -> list[dict]:
    _meshcat()
    import meshcat.animation as ma
    import meshcat.geometry as g
    from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
    from meshcat.path import Path as McPath

    root = McPath(("coopmanip",))
    cmds: list[dict] = []
    ks = _frames(result, max_frames)
    anim = ma.Animation(default_framerate=1)  # key times are simulated seconds
    t0 = float(result.time[ks[0]])
    moving = _arm_commands(plant, root, cmds)
    size = plant.obj.size
    half = 0.5 * np.asarray(size, dtype=float) if size is not None else None
    obj_geom = g.Box(list(2 * half)) if half is not None else g.Sphere(0.02)
    ghost_geom = g.Box(list(2 * 1.03 * half)) if half is not None else g.Sphere(0.0206)
    cmds.append(SetObject(obj_geom, g.MeshLambertMaterial(color=OBJECT_COLOR), root.append("object")).lower())
    ghost_mat = g.MeshLambertMaterial(color=GHOST_COLOR, opacity=0.35, transparent=True)
    cmds.append(SetObject(ghost_geom, ghost_mat, root.append("desired")).lower())
    t_stop = _stop_time(result.events)
    stop_path = root.append("object").append("stop")  # a child: it moves with the object
    stop_key = "/".join(stop_path.entries)
    if t_stop is not None:
        stop_geom = g.Box(list(2 * 1.08 * half)) if half is not None else g.Sphere(0.03)
        stop_mat = g.MeshLambertMaterial(color=STOP_COLOR, opacity=0.55, transparent=True)
        cmds.append(SetObject(stop_geom, stop_mat, stop_path).lower())
        cmds.append(SetProperty("visible", False, stop_path).lower())

    datas = [arm.model.createData() for arm in plant.arms]

    def poses(k: int) -> Iterator[tuple[str, np.ndarray]]:
        for i, arm in enumerate(plant.arms):
            pin.forwardKinematics(arm.model, datas[i], np.asarray(result.agents[i].q[k], dtype=float))
        for path, i, jid, M in moving:
            yield path, datas[i].oMi[jid].homogeneous @ M
        for name, p, qwxyz in (
            ("object", result.object_position[k], result.object_quat_wxyz[k]),
            ("desired", result.desired_position[k], result.desired_quat_wxyz[k]),
        ):
            T = np.eye(4)
            T[:3, :3] = matrix_from_quat(np.asarray(qwxyz, dtype=float))
            T[:3, 3] = np.asarray(p, dtype=float)
            yield f"coopmanip/{name}", T

    # The first sample as plain transforms too: shown before the animation is played.
    for path, T in poses(int(ks[0])):
        cmds.append(SetTransform(T, McPath(tuple(path.split("/")))).lower())
    for k in ks:
        t = float(result.time[k]) - t0
        with anim.at_frame(SimpleNamespace(path=McPath(())), t) as fr:
            for path, T in poses(int(k)):
                fr[path].set_transform(T)
            if t_stop is not None:  # a stop is logged after the last sample: that one shows it
                stopped = bool(result.time[k] >= t_stop or k == ks[-1])
                fr[stop_key].set_property("visible", "boolean", stopped)
    cmds.append(SetAnimation(anim, play=False, repetitions=1).lower())
    return cmds


def _stop_time(events: list[Event]) -> float | None:
    """The first stop's time (s; None: the run did not stop)."""
    stops = [e.time for e in events if marker_kind(e) == "stop" and np.isfinite(e.time)]
    return min(stops) if stops else None


def _caption(events: list[Event]) -> str:
    """The page's list of stops and failures (HTML, escaped); empty without any."""
    lines = [
        f'<div class="{marker_kind(e)}">{html.escape(marker_text(e))}: {html.escape(e.message)}</div>'
        for e in events
        if marker_kind(e) in ("stop", "failure")
    ]
    return f'<div id="view3d-events">{"".join(lines)}</div>' if lines else ""


def _camera(plant: PlantModel, result: SimulationResult) -> tuple[list[float], list[float]]:
    """Orbit target and camera position, in meshcat's "rotated" camera frame (three.js, y-up:
    world (x, y, z) is (x, z, -y) there), where its OrbitControls work: around the object's
    first position from 1.5 x the scene's extent; facing the x-z plane for planar scenes, from
    the (+x, -y, +z) octant otherwise."""
    centre = np.asarray(result.object_position[0], dtype=float)
    bases = np.array([arm.X_WB.translation for arm in plant.arms])
    size = plant.obj.size
    r_obj = 0.5 * float(np.max(size)) if size is not None else 0.02
    extent = max(0.3, float(np.max(np.linalg.norm(bases - centre, axis=1))) + r_obj)
    d = 1.5 * extent
    offset = np.array([0.0, -d, 0.0]) if plant.planar else np.array([0.6, -0.6, 0.6]) * d
    rot = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    return list(rot @ centre), list(rot @ (centre + offset))


#: The page's Content-Security-Policy: it may fetch nothing (``default-src 'none'``), as the report
#: and the sweep summary; its own inline scripts and styles run, and meshcat's textures and
#: buffers come from ``data:`` and ``blob:`` URLs it makes itself.
CSP = (
    "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; script-src 'unsafe-inline'; "
    "style-src 'unsafe-inline'; img-src data: blob:; connect-src data: blob:; worker-src blob:; "
    "form-action 'none'; base-uri 'none'\">"
)


#: The page's first script: it collects every error the page raises (window "error" events,
#: console.error, and what its Content-Security-Policy refused) for the status line.
ERRORS_SCRIPT = """<script>
window.__view3d_errors = [];
window.addEventListener("error", function (e) { window.__view3d_errors.push(String(e.message)); });
document.addEventListener("securitypolicyviolation", function (e) {
  window.__view3d_errors.push("CSP refused " + e.violatedDirective + " " + e.blockedURI);
});
(function () {
  var orig = console.error;
  console.error = function () {
    window.__view3d_errors.push(Array.prototype.map.call(arguments, String).join(" "));
    return orig.apply(console, arguments);
  };
})();
</script>"""


def view3d_html(plant: PlantModel, result: SimulationResult, title: str = "", max_frames: int = MAX_FRAMES) -> str:
    """The page's text (one file: viewer bundle, meshes and animation inlined)."""
    import umsgpack

    cmds = _commands(plant, result, max_frames)
    target, eye = (list(map(float, v)) for v in _camera(plant, result))
    blobs = ",\n".join(f'"{base64.b64encode(umsgpack.packb(c)).decode("ascii")}"' for c in cmds)
    bundle = _bundle().replace("</script", "<\\/script")
    return f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
{CSP}
<title>{html.escape(title or "coopmanip 3-D view")}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#view3d-status {{ position: absolute; left: 4px; bottom: 0; margin: 0; font: 11px monospace; color: #ddd; }}
#view3d-events {{ position: absolute; left: 6px; top: 4px; font: 13px sans-serif; max-width: 60vw; }}
#view3d-events .stop {{ color: #e01a1a; }}
#view3d-events .failure {{ color: #e08c00; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{_caption(result.events)}
<pre id="view3d-status">loading</pre>
{ERRORS_SCRIPT}
<script>
{bundle}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = [
{blobs}
];
function b64bytes(s) {{
  var bin = atob(s), out = new Uint8Array(bin.length);
  for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}}
// A shared mesh is sent once: its set_object is kept, and a "{CLONE}" command sets the same
// object (geometry and material) at another path.
var shared = {{}}, handle = viewer.handle_command.bind(viewer);
viewer.handle_command = function (cmd) {{
  if (cmd.type === "set_object") shared[cmd.path] = cmd;
  if (cmd.type !== "{CLONE}") return handle(cmd);
  return handle({{type: "set_object", object: shared[cmd.from].object, path: cmd.path}});
}};
commands.forEach(function (c) {{ viewer.handle_command_bytearray(b64bytes(c)); }});
viewer.controls.target.set({target[0]!r}, {target[1]!r}, {target[2]!r});
viewer.camera.position.set({eye[0]!r}, {eye[1]!r}, {eye[2]!r});
viewer.controls.update();
// meshcat plays an animation's actions only on "play": start them paused at t = 0 so that
// the time slider scrubs from the start (the animator's clock stays stopped until "play").
viewer.animator.actions.forEach(function (a) {{ a.play(); }});
viewer.animator.seek(0);
// view3d.html#t=SECONDS opens at that time (from the first sample), like moving the slider.
(function () {{
  var m = /[#&]t=([-+0-9.eE]+)/.exec(location.hash);
  if (m) {{ viewer.animator.seek(parseFloat(m[1])); viewer.animator.display_progress(parseFloat(m[1])); }}
}})();
viewer.gui.open();
viewer.animator.folder.open();
viewer.set_dirty();
// For tests and for a reader: after two drawn frames, the status line says "rendered"
// and lists any error the page raised (window.onerror and console.error).
requestAnimationFrame(function () {{ requestAnimationFrame(function () {{
  var st = document.getElementById("view3d-status");
  var meshes = 0;
  viewer.scene.traverse(function (o) {{ if (o.isMesh) meshes++; }});
  st.textContent = "rendered; animation " + viewer.animator.duration.toFixed(3) + " s, " +
    viewer.animator.actions.length + " tracks, " + meshes + " meshes; errors: " +
    JSON.stringify(window.__view3d_errors);
}}); }});
</script>
</body>
</html>
"""


def write_view3d(
    out: str | os.PathLike, plant: PlantModel, result: SimulationResult, title: str = "", max_frames: int = MAX_FRAMES
) -> Path:
    """Write the 3-D view of ``result`` to ``out`` (atomically) and return its path."""
    out = Path(out)
    text = view3d_html(plant, result, title, max_frames)
    with atomic_write(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out
