"""Videos of the simulated interaction with MuJoCo's offscreen renderer (``mujoco.Renderer``).

The scene is ``envs.humanoid.build_model(scale, with_actor=True)``: the reactor is the humanoid
(its qpos from the simulation), the actor is drawn as the model's 22 non-colliding mocap capsules
(``actor_<joint>``: position = the actor's joint, orientation = the joint's global rotation, here
from ``data.ik.rotations_from_positions`` of the actor's joints). Reactor red, actor blue (as
:mod:`humanx_jax.viz`).

The Unitree H1 reactor (``humanx react --robot h1``) has its own scene,
:func:`robot_scene_model`: ``envs.h1.build_spec(with_actor=True)`` with Unitree's visual meshes
(their own colours, dark grey) and the same floor, sky and light; :func:`robot_video` renders
it. Both scenes go through the same :class:`SceneRenderer` / :func:`render_interaction`.

Offscreen OpenGL: ``MUJOCO_GL=egl`` (set here by default; Mesa's EGL works on the CPU machines,
``osmesa`` and ``glfw`` do not). MuJoCo picks its GL backend when it is first imported; if it was
imported before with another backend, :func:`make_renderer` builds the renderer with an EGL
context anyway (see there).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from envs import humanoid as H  # noqa: E402
from humanx_jax import skeleton as S  # noqa: E402

REACTOR_RGBA = (0.84, 0.15, 0.16, 1.0)   # viz.REACTOR_COLOUR
ACTOR_RGBA = (0.12, 0.47, 0.71, 0.85)    # viz.ACTOR_COLOUR
ROBOT_RGBA = (0.22, 0.22, 0.25, 1.0)     # the H1's meshes: Unitree's black, lifted to be seen
ROBOT_VISUAL_GROUP = 2                   # Unitree's visual meshes (a group drawn by default)
ROBOT_COLLISION_GROUP = 3                # Unitree's collision geoms (drawn when no meshes)


def _add_floor_and_sky(spec: mujoco.MjSpec) -> None:
    """A checkered 40 m square floor (the spec's ``H.FLOOR_GEOM`` plane) and a gradient sky."""
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.78, 0.78, 0.78],
                     rgb2=[0.62, 0.62, 0.62], width=256, height=256)
    mat = spec.add_material(name="grid", texrepeat=[1, 1], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.55, 0.7, 0.88],
                     rgb2=[0.95, 0.96, 1.0], width=64, height=64)
    for g in spec.geoms:
        if g.name == H.FLOOR_GEOM:
            g.material = "grid"
            g.size = [20.0, 20.0, 0.05]
            g.rgba = [1.0, 1.0, 1.0, 1.0]


def _compile_lit(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a scene spec with the headlight both scenes use."""
    model = spec.compile()
    model.vis.headlight.ambient[:] = (0.35, 0.35, 0.35)
    model.vis.headlight.diffuse[:] = (0.55, 0.55, 0.55)
    return model


def scene_model(scale: float = 1.0) -> mujoco.MjModel:
    """The humanoid with the actor's mocap capsules, a checkered floor (40 m square) and a sky,
    reactor red and actor blue. Rendering only: the physics uses ``humanoid.build_model``."""
    spec = H.build_spec(scale, with_actor=True)
    _add_floor_and_sky(spec)
    model = _compile_lit(spec)
    for g in range(model.ngeom):
        if model.geom_group[g] == H.HUMANOID_GEOM_GROUP:
            model.geom_rgba[g] = REACTOR_RGBA
        elif model.geom_group[g] == H.ACTOR_GEOM_GROUP:
            model.geom_rgba[g] = ACTOR_RGBA
    return model


def robot_scene_model(actor_scale: float = 1.0) -> mujoco.MjModel:
    """The Unitree H1 with its visual meshes (``envs.h1.build_spec(with_actor=True)``), the
    actor's mocap capsules sized for ``actor_scale`` (blue), floor and sky as :func:`scene_model`.
    Where the H1 folder has no meshes (``envs.h1.has_meshes``: the bundled meshless copy) the
    robot is drawn with its collision geoms (Unitree's group 3, moved to the drawn group 2), with
    a note on stderr. Raises FileNotFoundError naming the folder when the H1 model is missing
    (``envs.h1``)."""
    from envs import h1

    meshes = h1.has_meshes()
    if not meshes:
        print(f"note: {h1.model_dir()} has no H1 meshes: the video draws the robot's collision "
              f"geoms (set ${h1.ENV_VAR} to Unitree's full folder for its meshes)",
              file=sys.stderr)
    spec = h1.build_spec(with_actor=True, actor_scale=actor_scale, meshes=meshes)
    _add_floor_and_sky(spec)
    model = _compile_lit(spec)
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH or (
                not meshes and model.geom_group[g] == ROBOT_COLLISION_GROUP):
            model.geom_group[g] = ROBOT_VISUAL_GROUP
            model.geom_rgba[g] = ROBOT_RGBA
            model.geom_matid[g] = -1
        elif model.geom_group[g] == H.ACTOR_GEOM_GROUP:
            model.geom_rgba[g] = ACTOR_RGBA
    return model


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """``mujoco.Renderer(model, height, width)`` on an EGL context.

    MuJoCo chooses its GL context class from ``MUJOCO_GL`` at import time. When it was imported
    before this module set ``MUJOCO_GL=egl`` (e.g. by another import in the same process) and the
    chosen backend is not EGL, the renderer's context class is swapped to EGL for this one
    construction (and restored at once), so a headless machine still renders.
    """
    from mujoco.rendering.classic import gl_context

    if os.environ.get("MUJOCO_GL", "").lower() != "egl" or gl_context._MUJOCO_GL == "egl":
        return mujoco.Renderer(model, height, width)
    from mujoco.egl import GLContext

    saved = gl_context.GLContext
    gl_context.GLContext = GLContext
    try:
        return mujoco.Renderer(model, height, width)
    finally:
        gl_context.GLContext = saved


def actor_global_quats(actor) -> np.ndarray:
    """Global joint rotations of an actor given by positions. actor: (..., 22, 3) -> (..., 22, 4)
    (inverse kinematics, then forward kinematics on the rest skeleton)."""
    from humanx_jax.data.ik import rotations_from_positions

    a = jnp.asarray(actor, jnp.float32)
    local = rotations_from_positions(a)
    _, glob = S.forward_kinematics(local, a[..., 0, :], S.rest_offsets())
    return np.asarray(glob, np.float64)


class SceneRenderer:
    """Renders frames of (reactor qpos, actor joints). scale: the humanoid's body scale;
    model: another scene with the actor's mocap bodies (e.g. :func:`robot_scene_model`;
    ``scale`` is then unused)."""

    def __init__(self, scale: float = 1.0, height: int = 480, width: int = 640,
                 model: mujoco.MjModel | None = None):
        model = scene_model(scale) if model is None else model
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.model = model
        self.data = mujoco.MjData(model)
        self.mocap = H.actor_mocap_ids(model)
        self.renderer = make_renderer(model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.elevation = -12.0

    def frame(self, qpos, actor, actor_quats=None) -> np.ndarray:
        """One RGB image (H, W, 3) uint8. qpos: (nq,) the humanoid; actor: (22, 3) joints;
        actor_quats: (22, 4) their global rotations (default: from the positions)."""
        d = self.data
        d.qpos[:] = np.asarray(qpos, np.float64)
        d.mocap_pos[self.mocap] = np.asarray(actor, np.float64)
        q = actor_global_quats(actor) if actor_quats is None else np.asarray(actor_quats)
        d.mocap_quat[self.mocap] = q
        mujoco.mj_kinematics(self.model, d)
        self.renderer.update_scene(d, self.camera)
        return self.renderer.render()

    def aim(self, reactor_root, actor_root, azimuth: float | None = None):
        """Point the camera at the midpoint of two pelvises (3,), looking across the line
        between them from ``max(3.5, 1.3 * distance + 2)`` m."""
        r, a = np.asarray(reactor_root, np.float64), np.asarray(actor_root, np.float64)
        mid = 0.5 * (r + a)
        d = a[:2] - r[:2]
        sep = float(np.linalg.norm(d))
        self.camera.lookat[:] = (mid[0], mid[1], 0.85)
        self.camera.distance = max(3.5, 1.3 * sep + 2.0)
        if azimuth is None:
            azimuth = float(np.degrees(np.arctan2(d[1], d[0]))) - 90.0 if sep > 1e-3 else 135.0
        self.camera.azimuth = azimuth

    def close(self):
        self.renderer.close()


def render_interaction(qpos, actor, scale: float = 1.0, size=(480, 640), every: int = 1,
                       follow: float = 0.1, model: mujoco.MjModel | None = None) -> np.ndarray:
    """Frames of a simulated interaction. qpos: (T, nq) reactor states (the humanoid's, or the
    robot's with ``model`` = :func:`robot_scene_model`); actor: (T, 22, 3).
    The camera looks across the two people (azimuth fixed from the median positions) and its
    target follows their midpoint with an exponential filter (``follow`` per frame).
    -> (F, H, W, 3) uint8, F = ceil(T / every)."""
    qpos = np.asarray(qpos, np.float64)
    actor = np.asarray(actor, np.float64)
    if qpos.ndim != 2 or actor.shape != (qpos.shape[0], S.NUM_JOINTS, 3):
        raise ValueError(f"render_interaction: qpos (T, nq) and actor (T, 22, 3) expected, got "
                         f"{qpos.shape} and {actor.shape}")
    quats = actor_global_quats(actor)
    sr = SceneRenderer(scale, size[0], size[1], model)
    try:
        d = np.median(actor[:, 0, :2] - qpos[:, :2], axis=0)
        az = float(np.degrees(np.arctan2(d[1], d[0]))) - 90.0 if np.linalg.norm(d) > 1e-3 else 135.0
        r_root, a_root = qpos[0, :3].copy(), actor[0, 0].copy()
        frames = []
        for t in range(qpos.shape[0]):
            r_root += follow * (qpos[t, :3] - r_root)
            a_root += follow * (actor[t, 0] - a_root)
            if t % every:
                continue
            sr.aim(r_root, a_root, az)
            frames.append(sr.frame(qpos[t], actor[t], quats[t]).copy())
    finally:
        sr.close()
    return np.stack(frames)


def interaction_video(path, qpos, actor, scale: float = 1.0, fps: float = 30.0,
                      every: int = 1, size=(480, 640), model: mujoco.MjModel | None = None
                      ) -> Path:
    """mp4 of a simulated interaction (see :func:`render_interaction`)."""
    from humanx_jax.viz import write_video

    frames = render_interaction(qpos, actor, scale, size, every, model=model)
    return write_video(path, frames, fps / every)


def actor_scale_of(actor) -> float:
    """Body scale of an actor given by joints (T, 22, 3) against the rest skeleton (for the
    size of its capsules)."""
    return float(S.standing_height(actor) / S.standing_height(S.REST_POSITIONS[None]))


def robot_frames(qpos, actor, size=(480, 640), every: int = 1) -> np.ndarray:
    """Frames of the H1 (qpos (T, 26)) next to the actor (T, 22, 3) in :func:`robot_scene_model`
    (actor capsules sized from the actor's joints). -> (F, H, W, 3) uint8."""
    model = robot_scene_model(actor_scale_of(actor))
    return render_interaction(qpos, actor, size=size, every=every, model=model)


def robot_video(path, qpos, actor, fps: float = 30.0, every: int = 1,
                size=(480, 640)) -> Path:
    """mp4 of the H1 reacting (see :func:`robot_frames`)."""
    from humanx_jax.viz import write_video

    return write_video(path, robot_frames(qpos, actor, size, every), fps / every)
