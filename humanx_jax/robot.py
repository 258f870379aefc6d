"""The Unitree H1 as the reactor (``humanx react --robot h1``): a planned human reaction in, the
robot's reaction out.

Pipeline (pure functions on host arrays; the JAX work inside is jit-compiled):

1. :func:`retarget_reaction`: the planned human reactor ``(T, 22, 3)`` retargeted onto the H1 by
   ``envs.retarget`` (batched Gauss-Newton IK, warm-started from the previous frame and smoothed
   in time, inside the joint limits; ``envs.h1_tracking.retarget_clips``), and the actor moved
   with the scene (``envs.h1_tracking.scene_factor`` / ``scale_actor``: scaled about the
   reactor's first pelvis ground point by the factor of the reactor's pelvis path), so that the
   actor stays at the right distance from the scaled robot.
2. :func:`simulate` (:func:`simulator`: many clips at once; only with an H1 tracking policy: a
   ``train/h1_tracker.py`` checkpoint, i.e. ``humanx train tracker --set tracker.robot=h1``):
   the H1 on MJX (``envs.h1_tracking.H1TrackingEnv`` in evaluation settings) driven by the
   policy to follow the retargeted reference, the actor in its observation. A robot that falls
   (mean keypoint distance to the reference above the env's ``eval_threshold``) is put back on
   the reference at that frame and the frame is counted as a physics event, as the human
   reactor's path does.
3. Without a policy the robot's reaction *is* the retargeted kinematic qpos (the **kinematic
   robot**, the default). :func:`robot_tracker_path` resolves ``--robot-tracker`` /
   ``--physics``: ``--robot-tracker shipped`` (or ``--physics`` alone) is the H1 policy that
   ships in ``humanx_jax/assets/h1_tracker``, trained on the 2-core CPU; it tracks about half of
   the held-out built-in clips to their end and none of the held-out CMU trials
   (benchmarks/NOTES.md), so the kinematic robot stays the default.

:func:`react_robot` runs 1 (+2) and returns the output dict; :func:`save_robot_npz` writes it
(keys in ``NPZ_KEYS``). Errors: :func:`check_model` (no H1 model folder: FileNotFoundError naming
the folder and ``$HUMANX_H1_DIR``), :func:`check_capture` (NaN frames, too short, not a person:
MotionFormatError), :func:`check_robot` (an unknown robot name: ValueError).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from humanx_jax.skeleton import FPS

ROBOTS = ("h1",)
KINEMATIC_NOTE = "kinematic robot: the retargeted qpos, not simulated"
SHIPPED = "shipped"       # --robot-tracker shipped: the H1 policy in humanx_jax/assets/h1_tracker
MIN_FRAMES = 2            # envs.motion_lib.MIN_CLIP_FRAMES: a frame to start on, one to track

# What save_robot_npz writes (T frames, K = 13 robot keypoints: envs.retarget.KEYPOINT_NAMES).
NPZ_KEYS = {
    "robot": "str: 'h1'",
    "mode": "str: 'physics' (simulated with an H1 tracker) or 'kinematic' (retargeted qpos)",
    "note": "str: what the robot reaction is (e.g. KINEMATIC_NOTE)",
    "fps": "float: 30",
    "robot_qpos": "(T, 26) float32 the robot's reaction: root position (m), root quaternion "
                  "(w, x, y, z), the 19 hinges (rad) in envs.h1.JOINT_NAMES order",
    "robot_keypoints": "(T, K, 3) float32 the robot's keypoints (world, m)",
    "keypoint_names": "(K,) str",
    "hinge_names": "(19,) str",
    "reference_qpos": "(T, 26) float32 the retargeted kinematic qpos (= robot_qpos when "
                      "kinematic)",
    "reference_keypoints": "(T, K, 3) float32 the scaled human reactor's keypoints the "
                           "retargeting fits (the 'scaled reference')",
    "keypoint_error": "(T,) float32 mean distance (m) of robot_keypoints to "
                      "reference_keypoints per frame",
    "tracking_error": "(T,) float32 mean distance (m) of robot_keypoints to the retargeted "
                      "qpos' keypoints (0 when kinematic)",
    "physics_events": "(E,) int frames where a fallen robot was put back on the reference",
    "actor": "(T, 22, 3) float32 the actor moved with the scene (the robot's world)",
    "actor_input": "(T, 22, 3) float32 the actor as given (calibrated)",
    "reactor_plan": "(T, 22, 3) float32 the planned human reactor (before retargeting)",
    "scene_factor": "float: the factor the actor was scaled by",
    "text": "str: the prompt ('' if none)",
}


def check_robot(name: str) -> str:
    """The robot name if known (``ROBOTS``), else ValueError listing the known ones."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}: expected one of {list(ROBOTS)} "
                         f"(or 'human' for the simulated person)")
    return name


def check_model() -> Path:
    """The H1 model folder (``envs.h1.model_dir``); FileNotFoundError naming the folder it
    looked in and ``$HUMANX_H1_DIR`` when the model is missing."""
    from envs import h1

    return h1.model_dir()


class RobotState(NamedTuple):
    """What a :class:`RobotReactor` carries from frame to frame (a pytree): ``retarget`` the
    online retargeting state (``envs.retarget.OnlineRetarget``: the scene fixed at the
    interaction's first frame, the last frame's solution) and ``qpos`` (26,) the last good
    pose."""

    retarget: object
    qpos: object


@dataclasses.dataclass(frozen=True, eq=False)
class RobotReactor:
    """The robot as the reactor of one interaction, frame by frame: the reactor frame of each
    step put on the robot by one warm-started inverse-kinematics step (``envs.retarget``'s
    ``online_start`` / ``online_step``, the solver of ``react --robot h1``). It lives inside the
    interaction step (``InteractionSystem(robot=...)``: the live loop's 30 Hz frame function and
    the batched rollouts) as static pieces; :meth:`start` and :meth:`step` are pure (jit/vmap).

    The **scene** (the centre at the first reactor pelvis' ground point, the scene factor = the
    robot/person leg-length ratio, the floor lift) is fixed at the interaction's first frame
    (the warm-up pose: standing, what the scaling statistics need); the **proportions** are
    measured on every frame (a planner's reactor changes size by 10-20 % over seconds: fixed
    at the start the robot was 45 mm from targets it cannot reach, measured per frame 11 mm).
    The actor is moved with the scene as ``react --robot h1`` moves it
    (``envs.h1_tracking.scale_actor``), so the robot stays at the planned distance from the
    person it reacts to.

    name: the robot (``ROBOTS``); config: ``envs.retarget.RetargetConfig`` (its ``iters`` are
    the Gauss-Newton iterations per frame; default: the batch retargeting's).
    """

    name: str = "h1"
    config: object = None

    def __post_init__(self):
        from envs import retarget as RT

        check_robot(self.name)
        if self.config is None:
            object.__setattr__(self, "config", RT.RetargetConfig())

    @functools.cached_property
    def kinematics(self):
        """``envs.retarget.Kinematics`` of the robot (static under jit)."""
        from envs import retarget as RT

        return RT.default_kinematics()

    def start(self, reactor) -> RobotState:
        """The robot at an interaction's first reactor frame. Pure (jit/vmap).
        reactor: (22, 3) the first reactor frame (standing: the warm-up pose)."""
        from envs import retarget as RT

        rt = RT.online_start(reactor, self.kinematics, self.config)
        return RobotState(rt, RT.pose_qpos(rt.ik.pose))

    def step(self, state: RobotState, reactor, actor):
        """One frame of the robot. Pure (jit/vmap). reactor, actor: (22, 3) the frame's
        (finite) reactor and actor joints (world, Z up, metres).
        -> (state, out): qpos (26,) the robot's pose (root position, quaternion w-x-y-z, the
        19 hinges), keypoints (K, 3) its keypoints (world), error () m their mean distance to
        the scaled reactor's keypoints, bad () bool (a non-finite solve, replaced by the
        previous frame's), actor (22, 3) the actor moved with the scene, scene_factor ()."""
        import jax
        import jax.numpy as jnp

        from envs import retarget as RT

        rt, qpos, target = RT.online_step(state.retarget, reactor, self.kinematics, self.config)
        ok = jnp.all(jnp.isfinite(qpos))
        rt = jax.tree_util.tree_map(lambda new, old: jnp.where(ok, new, old), rt, state.retarget)
        qpos = jnp.where(ok, qpos, state.qpos)
        kp = RT.keypoints_from_qpos(self.kinematics, qpos)
        err = jnp.mean(jnp.linalg.norm(kp - target, axis=-1))
        factor = rt.scaling.root[0]                 # the scene factor (x and y)
        scaled = RT.about_ground(jnp.asarray(actor, jnp.float32), rt.scaling.center, factor)
        return RobotState(rt, qpos), dict(qpos=qpos, keypoints=kp, error=err, bad=~ok,
                                          actor=scaled, scene_factor=factor)


def check_capture(joints, name: str = "actor", min_frames: int = MIN_FRAMES) -> np.ndarray:
    """A capture that can be retargeted, as float32 (T, 22, 3). MotionFormatError naming
    ``name`` for a wrong shape, NaN/inf frames left after loading, a person height outside
    0.5-2.5 m (``envs.retarget.check_joints``), or fewer than ``min_frames`` frames."""
    from envs import retarget as RT
    from humanx_jax.motion import MotionFormatError

    j = RT.check_joints(joints, name)
    if len(j) < min_frames:
        raise MotionFormatError(f"{name}: cannot retarget: {len(j)} frame(s), need at least "
                                f"{min_frames}")
    return j


def retarget_reaction(reactor, actor, predicted_actor=None, config=None,
                      name: str = "reactor") -> dict:
    """The planned human reaction on the H1, the actor moved with the scene.

    reactor, actor: (T, 22, 3) world joints, Z up, metres, floor at z = 0, 30 fps;
    predicted_actor: optional (T, 22, 3) the planner's prediction of the actor (default: actor);
    config: ``envs.retarget.RetargetConfig`` (default: its defaults, as the H1 tracker's data).
    -> dict: qpos (T, 26), keypoints (T, K, 3) the robot's, targets (T, K, 3) the scaled human
    keypoints fitted, error (T, K) their distances (m), actor / predicted_actor (T, 22, 3)
    scaled with the scene, scene_factor, scale (the robot/person height ratio): one clip of
    :func:`retarget_reactions`.
    """
    out = retarget_reactions([reactor], [actor], None if predicted_actor is None
                             else [predicted_actor], config, names=[name], batch=1)
    scalars = ("scene_factor", "scale")
    return {k: float(v[0]) if k in scalars else v[0] for k, v in out.items() if k != "seconds"}


def retarget_reactions(reactors, actors, predicted_actors=None, config=None, names=None,
                       batch: int = 32) -> dict:
    """Many planned human reactions on the H1 at once, each actor moved with its scene.

    reactors, actors: N clips (T_i, 22, 3) each (or (N, T, 22, 3) arrays), as
    :func:`retarget_reaction`'s; predicted_actors: optional, the same shapes (default: the
    actors); names: N names for error messages (default 'reactor i'); batch: clips per
    jit-compiled vmap call (``envs.h1_tracking.retarget_clips``: a smaller last batch is
    padded up to it; 32, as the H1 tracker's library builder, shares its compile).
    -> dict of N-long lists (arrays when the clips are equally long: (N, T, ...)) of
    :func:`retarget_reaction`'s values, plus ``seconds`` of the retargeting (one compile per
    padded length and batch size the first time).
    """
    from envs import h1_tracking as HT
    from envs import retarget as RT

    config = RT.RetargetConfig() if config is None else config
    names = [f"reactor {i}" for i in range(len(reactors))] if names is None else list(names)
    r = [check_capture(x, n) for x, n in zip(reactors, names)]
    a = [np.asarray(x, np.float32) for x in actors]
    p = a if predicted_actors is None else [np.asarray(x, np.float32) for x in predicted_actors]
    if not (len(a) == len(p) == len(r) == len(names)):
        raise ValueError(f"{len(r)} reactors, {len(a)} actors, {len(p)} predicted actors, "
                         f"{len(names)} names: expected one of each per clip")
    for n, ri, ai, pi in zip(names, r, a, p):
        for what, x in (("actor", ai), ("predicted actor", pi)):
            if x.shape != ri.shape or not np.isfinite(x).all():
                raise ValueError(f"{n}: {what} must be finite {ri.shape} like the reactor, got "
                                 f"{x.shape}")
    t0 = time.time()
    res = HT.retarget_clips(r, names, config, batch=batch)
    seconds = time.time() - t0
    k = [HT.scene_factor(ri, config) for ri in r]
    out = dict(qpos=[np.asarray(x.qpos, np.float32) for x in res],
               keypoints=[np.asarray(x.keypoints, np.float32) for x in res],
               targets=[np.asarray(x.targets, np.float32) for x in res],
               error=[np.asarray(x.error, np.float32) for x in res],
               actor=[HT.scale_actor(ai, ri, ki) for ai, ri, ki in zip(a, r, k)],
               predicted_actor=[HT.scale_actor(pi, ri, ki) for pi, ri, ki in zip(p, r, k)],
               scene_factor=[float(ki) for ki in k], scale=[float(x.scale) for x in res])
    if len({len(x) for x in r}) == 1:
        out = {key: np.asarray(v, np.float32) for key, v in out.items()}
    return {**out, "seconds": seconds}


# --------------------------------------------------------------------------------------------
# The H1 tracking policy
def trained_robot(tracker) -> str | None:
    """The ``tracker.robot`` a tracker checkpoint was trained for ("h1", "smpl"), from its meta
    (the training libraries' record, else its config); None when neither says."""
    m = tracker.meta
    return (m.get("libraries") or {}).get("robot") or \
        (m.get("config") or {}).get("tracker", {}).get("robot")


def default_robot_tracker_path() -> Path:
    """The shipped H1 tracking policy's folder (``humanx_jax/assets/h1_tracker``; may not exist)."""
    from humanx_jax import checkpoint as ckpt

    return ckpt.ASSETS / "h1_tracker"


def robot_tracker_path(tracker, physics: bool | None = None) -> Path | None:
    """The H1 policy to simulate the robot with, from ``--robot-tracker`` and ``--physics``.

    tracker: None, a checkpoint folder or ``"shipped"`` (:func:`default_robot_tracker_path`);
    physics: ``--physics`` (True), ``--no-physics`` (False) or neither (None).
    -> the folder, or None for the kinematic robot: kinematic unless a policy is named or
    ``--physics`` is given (which then means the shipped one); ``--no-physics`` wins.
    FileNotFoundError when the shipped policy is asked for and absent."""
    if physics is False:
        return None
    if tracker is None and not physics:
        return None
    if tracker is None or str(tracker) == SHIPPED:
        path = default_robot_tracker_path()
        if not path.exists():
            raise FileNotFoundError(f"no shipped H1 tracker at {path}; train one with `humanx "
                                    "train tracker --set tracker.robot=h1` and pass "
                                    "--robot-tracker RUN/checkpoints")
        return path
    return Path(tracker)


def load_robot_tracker(path):
    """A ``humanx_jax.policy.Tracker`` trained for the H1 (``train/h1_tracker.py``'s checkpoint
    format: a tracker checkpoint whose observation/action sizes are the H1 env's).
    FileNotFoundError for a missing folder; ValueError for a checkpoint of another body."""
    from envs import h1_tracking as HT
    from humanx_jax import checkpoint as ckpt
    from humanx_jax import policy as P

    path = default_robot_tracker_path() if str(path) == SHIPPED else Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no H1 tracker checkpoint at {path}")
    try:
        trk = P.load_tracker(path)
    except ckpt.CheckpointError as e:
        raise ValueError(f"--robot-tracker {path}: {e}") from e
    robot = trained_robot(trk)
    sizes = (int(trk.meta.get("obs_size", -1)), int(trk.meta.get("action_size", -1)))
    if (robot not in (None, "h1")) or sizes != (HT.OBS_SIZE, HT.ACTION_SIZE):
        raise ValueError(f"{path}: not an H1 tracker (robot {robot!r}, observation/action sizes "
                         f"{sizes}; the H1 env's are {(HT.OBS_SIZE, HT.ACTION_SIZE)}): train one "
                         f"with `humanx train tracker --set tracker.robot=h1`")
    return trk


def tracker_env_config(tracker):
    """The ``envs.tracking.EnvConfig`` the policy was trained with, in evaluation settings: no
    actor noise, mismatch or absence, the 0.5 m mean-keypoint failure rule, no auto-restart."""
    from envs import tracking as TR

    env = dict(tracker.env_config)
    fields = {f.name for f in dataclasses.fields(TR.EnvConfig)}
    unknown = sorted(set(env) - fields)
    if unknown:
        raise ValueError(f"H1 tracker checkpoint: unknown env settings {unknown}")
    return TR.EnvConfig(**{**env, "mismatch_prob": 0.0, "actor_noise_std": 0.0,
                           "absent_prob": 0.0, "eval_mode": True, "restart_on_done": False})


def simulator(tracker, clips: int, frames: int, config=None, compiler_options=None):
    """The H1 on MJX following retargeted reactions with a tracking policy, many clips at once.

    tracker: a loaded H1 tracker (:func:`load_robot_tracker`); clips, frames: the batch size N
    and clip length T it runs (static); config: ``envs.retarget.RetargetConfig``;
    compiler_options: XLA options of the one compile (tests pass
    ``{"xla_backend_optimization_level": "0"}``).
    -> ``run(reactors, actors, predicted_actors=None, seed=0, retargeted=None)``: reactors,
    actors, predicted_actors (N, T, 22, 3) as :func:`retarget_reaction`'s (the reference
    library is ``envs.h1_tracking.build`` of them: the same retargeting and scene scaling;
    retargeted: optional N (qpos (T, 26), error (T, 13)) pairs of :func:`retarget_reactions`
    under the same config, which spares the inverse kinematics); returns dict:
    qpos (N, T, 26) simulated (frame 0 = the reference's), reference_qpos (N, T, 26), fell
    (N, T) bool, the frames where a fallen robot was reset onto the reference, seconds of the
    rollout (compile excluded). The rollout (``vmap`` over the clips of one ``lax.scan`` over
    frames) is compiled on the first call, with the library as an argument, so later calls
    with other reactions reuse it.
    """
    import copy

    import jax
    import jax.numpy as jnp

    from envs import h1_tracking as HT
    from envs import retarget as RT

    config = RT.RetargetConfig() if config is None else config
    env_config = tracker_env_config(tracker)
    N, T = int(clips), int(frames)
    state: dict = {}

    def rollout(params, env, rng, clip):
        s0 = env.reset_to(rng, clip, 0)

        def body(s, _):
            s1 = env.step(s, tracker.act(params, s.obs))
            fell = (s1.metrics["fail"] > 0) & (s1.info["t"] < T - 1)
            back = env.reset_to(s1.info["rng"], clip, s1.info["t"])
            s2 = jax.tree.map(lambda b, x: jnp.where(fell, b, x), back, s1)
            return s2, (s2.pipeline_state.qpos, fell)

        _, (q, fell) = jax.lax.scan(body, s0, None, length=T - 1)
        return (jnp.concatenate([s0.pipeline_state.qpos[None], q]),
                jnp.concatenate([jnp.zeros((1,), bool), fell]))

    def batch(params, lib, keys):
        env = copy.copy(state["env"])     # the compiled env reads the library given here
        env.lib = lib
        if N == 1:     # no vmap of one: it compiled slower (93 s against 71 s, loaded CPU)
            return jax.tree.map(lambda x: x[None], rollout(params, env, keys[0], 0))
        return jax.vmap(lambda k, c: rollout(params, env, k, c))(keys, jnp.arange(N))

    def run(reactors, actors, predicted_actors=None, seed: int = 0, retargeted=None) -> dict:
        r = [check_capture(x, f"reactor {i}") for i, x in enumerate(reactors)]
        if len(r) != N or any(len(x) != T for x in r):
            raise ValueError(f"robot.simulator: compiled for {N} clips of {T} frames, got "
                             f"{[len(x) for x in r]}")
        lib = HT.build(r, [np.asarray(a, np.float32) for a in actors],
                       [f"reaction {i}" for i in range(N)],
                       None if predicted_actors is None else list(predicted_actors), config,
                       retargeted)
        key = jax.random.PRNGKey(seed)
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(N))
        if "fn" not in state:
            state["env"] = HT.H1TrackingEnv(lib, env_config)
            state["fn"] = jax.jit(batch).lower(tracker.params, lib, keys).compile(
                compiler_options)
        t0 = time.time()
        qpos, fell = jax.device_get(state["fn"](tracker.params, lib, keys))
        return dict(qpos=np.asarray(qpos, np.float32),
                    reference_qpos=np.asarray(lib.qpos, np.float32).reshape(N, T, -1),
                    fell=np.asarray(fell), seconds=time.time() - t0)

    return run


def simulate(reactor, actor, tracker, predicted_actor=None, config=None, seed: int = 0,
             compiler_options=None, retargeted=None) -> dict:
    """The H1 on MJX following the retargeted reaction with a tracking policy: one clip of
    :func:`simulator`.

    reactor, actor, predicted_actor, config: as :func:`retarget_reaction`; tracker: a loaded
    H1 tracker (:func:`load_robot_tracker`); compiler_options: as :func:`simulator`'s;
    retargeted: optional (qpos (T, 26), error (T, 13)) of :func:`retarget_reaction` for this
    reactor under ``config`` (not retargeted again).
    -> dict: qpos (T, 26) simulated (frame 0 = the reference's), reference_qpos (T, 26),
    events (E,) frames where a fallen robot was reset onto the reference, seconds (incl. compile).
    """
    t0 = time.time()
    r = check_capture(reactor, "reactor")
    run = simulator(tracker, 1, len(r), config, compiler_options)
    out = run([r], [actor], None if predicted_actor is None else [predicted_actor], seed,
              None if retargeted is None else [retargeted])
    return dict(qpos=out["qpos"][0], reference_qpos=out["reference_qpos"][0],
                events=np.nonzero(out["fell"][0])[0].astype(np.int64),
                seconds=time.time() - t0)


# --------------------------------------------------------------------------------------------
def react_robot(reactor, actor, tracker=None, predicted_actor=None, config=None, seed: int = 0,
                compiler_options=None) -> dict:
    """The robot's reaction to the actor, given the planned human reaction.

    reactor, actor: (T, 22, 3) (the planned human reactor and the actor, world, 30 fps);
    tracker: None (kinematic: the retargeted qpos is the reaction) or a loaded H1 tracker
    (:func:`load_robot_tracker`: simulated on MJX, :func:`simulate`).
    -> dict: mode ('kinematic' / 'physics'), note, qpos (T, 26) the robot's reaction,
    keypoints (T, K, 3) its keypoints, actor (T, 22, 3) scaled with the scene,
    keypoint_error (T,) mean distance (m) of the robot's keypoints to the scaled human
    reference, tracking_error (T,) to the retargeted qpos' keypoints, reference_qpos,
    reference_keypoints (the scaled human keypoints), retarget_keypoints, events (E,),
    scene_factor, seconds.
    """
    import jax.numpy as jnp

    from envs import retarget as RT

    t0 = time.time()
    rt = retarget_reaction(reactor, actor, predicted_actor, config)
    out = dict(reference_qpos=rt["qpos"], reference_keypoints=rt["targets"],
               retarget_keypoints=rt["keypoints"], actor=rt["actor"],
               scene_factor=rt["scene_factor"])
    if tracker is None:
        qpos, kp, events = rt["qpos"], rt["keypoints"], np.zeros(0, np.int64)
        mode, note = "kinematic", KINEMATIC_NOTE
    else:
        sim = simulate(reactor, actor, tracker, predicted_actor, config, seed, compiler_options,
                       retargeted=(rt["qpos"], rt["error"]))
        qpos, events = sim["qpos"], sim["events"]
        kp = np.asarray(RT.keypoints_from_qpos(RT.default_kinematics(), jnp.asarray(qpos)),
                        np.float32)
        mode = "physics"
        note = (f"simulated H1 (MJX) driven by an H1 tracking policy, {len(events)} physics "
                f"event(s)")
    err = np.linalg.norm(kp - rt["targets"], axis=-1).mean(-1).astype(np.float32)
    trk = np.linalg.norm(kp - rt["keypoints"], axis=-1).mean(-1).astype(np.float32)
    out.update(mode=mode, note=note, qpos=np.asarray(qpos, np.float32), keypoints=kp,
               keypoint_error=err, tracking_error=trk, events=events,
               seconds=time.time() - t0)
    return out


def save_robot_npz(path, out: dict, reactor_plan, actor_input, text: str | None = None) -> Path:
    """Write a :func:`react_robot` result (keys and shapes: ``NPZ_KEYS``), atomically."""
    from envs import h1
    from envs import retarget as RT
    from humanx_jax.motion import atomic_write

    arrays = dict(robot=np.array("h1"), mode=np.array(out["mode"]), note=np.array(out["note"]),
                  fps=np.float32(FPS), robot_qpos=out["qpos"], robot_keypoints=out["keypoints"],
                  keypoint_names=np.array(RT.KEYPOINT_NAMES),
                  hinge_names=np.array(h1.JOINT_NAMES), reference_qpos=out["reference_qpos"],
                  reference_keypoints=out["reference_keypoints"],
                  keypoint_error=out["keypoint_error"], tracking_error=out["tracking_error"],
                  physics_events=np.asarray(out["events"], np.int64), actor=out["actor"],
                  actor_input=np.asarray(actor_input, np.float32),
                  reactor_plan=np.asarray(reactor_plan, np.float32),
                  scene_factor=np.float32(out["scene_factor"]), text=np.array(text or ""))
    assert set(arrays) == set(NPZ_KEYS)
    return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def summary(out: dict) -> dict:
    """A one-line JSON-able summary of a :func:`react_robot` result."""
    from envs import h1
    from envs import retarget as RT

    kin = RT.default_kinematics()
    lim = h1.joint_range(RT.default_model())
    q = out["qpos"][:, 7:]
    over = np.maximum(np.maximum(lim[:, 0] - q, q - lim[:, 1]), 0.0)
    return {"mode": out["mode"], "frames": int(len(out["qpos"])),
            "keypoint_error_mm": round(1000 * float(out["keypoint_error"].mean()), 1),
            "keypoint_error_max_mm": round(1000 * float(out["keypoint_error"].max()), 1),
            "tracking_error_mm": round(1000 * float(out["tracking_error"].mean()), 1),
            "limit_violations": RT.limit_violations(kin, out["qpos"], tol=1e-3),
            "max_limit_excess_rad": round(float(over.max()), 4),
            "physics_events": int(len(out["events"])),
            "scene_factor": round(float(out["scene_factor"]), 3),
            "min_pelvis_distance_m": round(float(np.min(np.linalg.norm(
                out["actor"][:, 0, :2] - out["qpos"][:, :2], axis=-1))), 3),
            "seconds": round(float(out["seconds"]), 1)}
