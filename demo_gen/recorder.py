"""A gym wrapper that records what a ManiSkill trajectory file and keystep discovery need."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from polarnet_ms.planning.executor import gripper_action

# RLBench: the gripper counts as open when its open amount exceeds 0.95. We read the commanded
# amount (the action's gripper value), not the measured one: fingers held at their open limit
# still flex by a millimetre when the arm accelerates.
OPEN_ACTION_THRESHOLD = gripper_action(0.95)


def _stack_states(states: list[dict]) -> dict:
    first = states[0]
    return {k: (_stack_states([s[k] for s in states]) if isinstance(first[k], dict)
                else np.stack([np.asarray(s[k])[0] for s in states]).astype(np.float32))
            for k in first}


class TrajectoryRecorder(gym.Wrapper):
    """Per control step: the action, env state, success; per frame: arm joint velocities, gripper open (0/1)."""

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self.actions, self.success = [], []
        self.states = [self._state()]
        self.joint_velocities, self.gripper_open = [self._qvel()], [1.0]  # reset opens the gripper
        return out

    def _state(self) -> dict:
        return _to_numpy(self.env.unwrapped.get_state_dict())

    def _qvel(self) -> np.ndarray:
        return self.env.unwrapped.agent.robot.get_qvel()[0, :7].cpu().numpy()

    def step(self, action):
        out = self.env.step(action)
        self.actions.append(np.asarray(action, dtype=np.float32))
        self.success.append(bool(np.asarray(out[4]["success"]).any()))
        self.states.append(self._state())
        self.joint_velocities.append(self._qvel())
        self.gripper_open.append(1.0 if float(np.asarray(action)[-1]) > OPEN_ACTION_THRESHOLD else 0.0)
        return out

    def state_at(self, frame: int) -> dict:
        return self.states[frame]

    def stacked_states(self) -> dict:
        return _stack_states(self.states)


def _to_numpy(tree):
    if isinstance(tree, dict):
        return {k: _to_numpy(v) for k, v in tree.items()}
    return tree.cpu().numpy() if hasattr(tree, "cpu") else np.asarray(tree)
