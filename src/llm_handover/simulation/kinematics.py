"""IK reachability of gripper poses on the Panda, in its own headless PyBullet client (reusable)."""

from __future__ import annotations

from typing import Any

import numpy as np

from llm_handover.errors import MotionPlanningError
from llm_handover.simulation.config import SimulationConfig


class PandaKinematics:
    """A Panda alone (no table, no object) for IK queries; use as a context manager or call close().

    ``reachable(gripper2world)`` is the callback the handover-orientation search takes.
    """

    def __init__(self, config: SimulationConfig | None = None):
        from llm_handover.simulation import world as W
        from llm_handover.simulation.panda import Panda

        self.config = config or SimulationConfig()
        pb = W.pybullet()
        client = W.connect(self.config)
        with W._stdout_to_stderr():
            base = self.config.base2world
            robot = pb.loadURDF(W.panda_urdf_path(), base[:3, 3].tolist(), W.quat_from_matrix(base[:3, :3]),
                                useFixedBase=True, physicsClientId=client)
        self._world = W.World(client=client, table_id=-1, robot_id=robot, config=self.config)
        self.panda = Panda(self._world)
        self.n_queries = 0

    def ik(self, gripper2world: np.ndarray, seed: Any = None) -> np.ndarray:
        self.n_queries += 1
        return self.panda.ik(np.asarray(gripper2world, float), seed=seed).q

    def reachable(self, gripper2world: np.ndarray) -> bool:
        """Whether the Panda reaches ``gripper2world`` within its joint limits: :meth:`Panda.quick_ik`
        (a few ms), and only when that finds nothing the full :meth:`Panda.ik` (its least-squares
        restarts). Either way the answer is a configuration that forward kinematics confirmed."""
        self.n_queries += 1
        T = np.asarray(gripper2world, float)
        return self.panda.quick_ik(T) is not None or self.panda.reachable(T)

    __call__ = reachable

    def approach_clear(self, grasp2world: np.ndarray, width: float = 0.04) -> bool:
        """Whether the straight approach to the gripper pose ``grasp2world`` (pad-midpoint frame, jaws
        ``width`` + 2 cm open) has an arm configuration that keeps every link from link 4 on clear of the
        table (the object is not modelled here): :func:`~llm_handover.simulation.execute.plan_approach`."""
        from llm_handover.simulation.execute import grasptarget_from_grasp, plan_approach

        self.n_queries += 1
        try:
            plan_approach(self.panda, grasptarget_from_grasp(np.asarray(grasp2world, float)), float(width),
                          {"table": self._table()})
            return True
        except MotionPlanningError:
            return False

    def _table(self) -> int:
        if getattr(self, "_table_id", None) is None:
            from llm_handover.simulation import world as W

            pb = W.pybullet()
            sx, sy = self.config.table_size_xy
            th = 0.04
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[sx / 2, sy / 2, th / 2],
                                          physicsClientId=self._world.client)
            cx, cy = self.config.table_center_xy
            self._table_id = pb.createMultiBody(0, col, -1, [cx, cy, -th / 2], physicsClientId=self._world.client)
        return self._table_id

    def close(self) -> None:
        self._world.close()

    def __enter__(self) -> "PandaKinematics":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
