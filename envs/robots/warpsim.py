"""A minimal batched mujoco-warp runner for robot checks, the scripted grasp and the benchmark.

Not the task env (that lives in ``envs/tasks``): just model+data on a warp device, servo targets
in, state out, with ``steps_per_call`` physics steps captured into one warp graph (CPU and CUDA).
"""

from __future__ import annotations

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp


class WarpSim:
    def __init__(self, model: mujoco.MjModel, nworld: int, steps_per_call: int = 1,
                 device: str = "cpu", nconmax: int = 64, njmax: int = 256, capture: bool = True,
                 qpos0: np.ndarray | None = None, ctrl0: np.ndarray | None = None):
        self.mjm = model
        self.nworld = nworld
        self.steps_per_call = steps_per_call
        self.device = wp.get_device(device)
        host = mujoco.MjData(model)
        if qpos0 is not None:
            host.qpos[:] = qpos0
        if ctrl0 is not None:
            host.ctrl[:] = ctrl0
        mujoco.mj_forward(model, host)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(model)
            # nconmax/njmax are per world in mujoco-warp 4.0 (docs/reference.md §7).
            self.d = mjw.put_data(model, host, nworld=nworld, nconmax=nconmax, njmax=njmax)
            self.graph = None
            if capture:
                mjw.step(self.m, self.d)  # compile kernels outside the capture
                self.reset(qpos0 if qpos0 is not None else model.qpos0, host.ctrl)
                with wp.ScopedCapture() as cap:
                    self._steps()
                self.graph = cap.graph

    def _steps(self) -> None:
        for _ in range(self.steps_per_call):
            mjw.step(self.m, self.d)

    def step(self) -> None:
        """Advance every world by ``steps_per_call`` physics steps."""
        with wp.ScopedDevice(self.device):
            if self.graph is not None:
                wp.capture_launch(self.graph)
            else:
                self._steps()

    def reset(self, qpos: np.ndarray, ctrl: np.ndarray | None = None) -> None:
        """Every world to ``qpos`` (nq,) or (nworld, nq), at rest."""
        qpos = np.broadcast_to(np.asarray(qpos, np.float32), (self.nworld, self.mjm.nq))
        self.d.qpos.assign(np.ascontiguousarray(qpos))
        self.d.qvel.zero_()
        self.d.qacc_warmstart.zero_()
        if ctrl is not None:
            self.set_ctrl(ctrl)
        with wp.ScopedDevice(self.device):
            mjw.forward(self.m, self.d)

    def set_ctrl(self, ctrl: np.ndarray) -> None:
        ctrl = np.broadcast_to(np.asarray(ctrl, np.float32), (self.nworld, self.mjm.nu))
        self.d.ctrl.assign(np.ascontiguousarray(ctrl))

    @property
    def qpos(self) -> np.ndarray:
        return self.d.qpos.numpy().copy()  # CPU numpy() is a view

    @property
    def qvel(self) -> np.ndarray:
        return self.d.qvel.numpy().copy()  # CPU numpy() is a view

    @property
    def xpos(self) -> np.ndarray:
        return self.d.xpos.numpy().copy()  # CPU numpy() is a view

    @property
    def site_xpos(self) -> np.ndarray:
        return self.d.site_xpos.numpy().copy()  # CPU numpy() is a view

    @property
    def ncon(self) -> np.ndarray:
        return self.d.nacon.numpy().copy()
