"""Many Fetch Reach episodes stepped on one MuJoCo model, each in its own ``MjData``, without the env's overhead.

``FetchBatch(n).envs`` are ``n`` stand-ins for ``certify/FetchReach-v0`` instances
(``reset``, ``step``, ``state``, as ``certify.simulator_rollout.env_rollout`` uses
them) that share one MjModel. A reset is done by one real ``FetchReachEnv`` (the
template) whose whole MjData is then copied (``mj_copyData``: positions, velocities,
the solver's warm start, mocap), so starts are the env's own. A step is the
stock ``FetchReach-v4`` step with its name lookups resolved once: the mocap is
moved to the gripper body's pose plus 0.05 x the action (float32 arithmetic, as
the stock ``_set_action``), ``n_substeps`` ``mj_step``, the blocked fingers reset
and ``mj_forward``, then the stock observation. Trajectories are bit-identical to
stepping ``FetchReachEnv`` instances (tested with the scripted greedy policy and
the shipped SAC + HER agent).

Why not ``mujoco.rollout``: it steps many states in C threads and takes mocap
poses as controls (``control_spec`` with ``mjSTATE_MOCAP_POS | mjSTATE_MOCAP_QUAT``),
but each call starts the constraint solver's warm start from ``initial_warmstart``
(zero if none) and never returns the final one; a closed-loop rollout (one call per
env step, the policy queried in between) therefore loses the warm start every
step and drifts from the env's trajectories (about 1e-16 in qvel per step, growing),
so it cannot give the same trajectories.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from certify.envs.fetch import FetchReachEnv, state_of_observation


class FetchBatch:
    """``n`` Fetch Reach episodes on one model; ``envs[k]`` behaves as a ``FetchReachEnv`` for rollouts."""

    def __init__(self, n: int, **env_kwargs: Any):
        import mujoco

        self._mujoco = mujoco
        self.template = FetchReachEnv(**env_kwargs)
        sim = self.template.sim
        m = self.model = sim.model
        obj = mujoco.mjtObj
        self.n_substeps = int(sim.n_substeps)
        self.dt = self.n_substeps * m.opt.timestep  # as the stock generate_mujoco_observations
        self.low, self.high = sim.action_space.low, sim.action_space.high
        self.block_gripper = bool(sim.block_gripper)
        if sim.has_object or m.nu or m.nmocap != 1:
            raise ValueError("FetchBatch steps Fetch Reach only (no object, no actuators, one mocap weld)")
        # the weld's mocap body and the body it holds (stock reset_mocap2body_xpos)
        eq = [k for k in range(m.neq) if m.eq_type[k] == mujoco.mjtEq.mjEQ_WELD]
        b1, b2 = int(m.eq_obj1id[eq[0]]), int(m.eq_obj2id[eq[0]])
        self.mocap, self.welded = (int(m.body_mocapid[b1]), b2) if m.body_mocapid[b1] != -1 else \
            (int(m.body_mocapid[b2]), b1)
        self.grip = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "robot0:grip")
        robot = [n for n in sim._model_names.joint_names if n.startswith("robot")]
        self.robot_qpos = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, obj.mjOBJ_JOINT, n)] for n in robot])
        self.robot_qvel = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, obj.mjOBJ_JOINT, n)] for n in robot])
        self.fingers = [int(m.jnt_qposadr[mujoco.mj_name2id(m, obj.mjOBJ_JOINT, f"robot0:{s}_gripper_finger_joint")])
                        for s in ("l", "r")]
        self.envs = [FetchSlot(self) for _ in range(int(n))]

    def close(self) -> None:
        self.template.close()


class FetchSlot:
    """One episode of a ``FetchBatch``: its own MjData, the template's task family; see the module docstring."""

    def __init__(self, batch: FetchBatch):
        self.batch = batch
        self.data = batch._mujoco.MjData(batch.model)
        self.state = np.asarray(batch.template.model.params.start, dtype=np.float64)
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        b, env = self.batch, self.batch.template
        obs, info = env.reset(seed=seed, options=options)
        b._mujoco.mj_copyData(self.data, b.model, env.sim.data)
        self.task, self.goal, self.state, self.t = env.task, env.goal.copy(), env.state.copy(), 0
        return obs, info

    def _observe(self) -> dict:
        """The stock ``_get_obs`` (no object: grip position, fingers, grip velocity, finger velocities)."""
        b, d = self.batch, self.data
        jacp = np.zeros((3, b.model.nv))
        b._mujoco.mj_jacSite(b.model, d, jacp, None, b.grip)
        grip_pos = d.site_xpos[b.grip]
        grip_velp = (jacp @ d.qvel) * b.dt
        gripper_state = d.qpos[b.robot_qpos][-2:]
        gripper_vel = d.qvel[b.robot_qvel][-2:] * b.dt
        obs = np.concatenate([grip_pos, gripper_state, grip_velp, gripper_vel])
        return {"observation": obs, "achieved_goal": grip_pos.copy(), "desired_goal": self.goal.copy()}

    def step(self, action):
        b, d, mj = self.batch, self.data, self.batch._mujoco
        a = np.clip(np.asarray(action, dtype=np.float32).reshape(4), -1.0, 1.0)  # FetchReachEnv.step
        a = np.clip(a, b.low, b.high)  # the stock step, in the action space's float32
        pos_ctrl = a[:3].copy()
        pos_ctrl *= 0.05  # float32, as the stock _set_action, then widened like its concatenate
        d.mocap_pos[b.mocap] = d.xpos[b.welded]
        d.mocap_quat[b.mocap] = d.xquat[b.welded]
        d.mocap_pos[:] = d.mocap_pos + pos_ctrl.astype(np.float64)
        d.mocap_quat[:] = d.mocap_quat + np.array([1.0, 0.0, 1.0, 0.0])
        mj.mj_step(b.model, d, nstep=b.n_substeps)
        if b.block_gripper:  # the stock _step_callback
            d.qpos[b.fingers[0]] = 0.0
            d.qpos[b.fingers[1]] = 0.0
            mj.mj_forward(b.model, d)
        obs = self._observe()
        self.state = state_of_observation(obs)
        self.t += 1
        success = bool(self.task.goal.contains(self.state))
        truncated = (not success) and self.t >= self.task.horizon
        return obs, 0.0, success, truncated, {"is_success": success}

    def close(self) -> None:
        """Nothing of its own to release (``FetchBatch.close`` closes the template)."""
