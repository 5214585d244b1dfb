"""Facts a task declares that the learning side needs, as its dataset, cache or checkpoint recorded them.

Data written before a fact was recorded (datasets before ``keeps_table_points`` reached trajectory.json, the
shipped checkpoints) falls back to the task's class attribute: the one place that imports ``task_defs`` (and
so the simulator) from training or a policy, and only for such data.
"""

from __future__ import annotations


def keeps_table_points(task: str, recorded: bool | None) -> bool:
    """Whether ``task``'s point clouds keep the table: ``recorded`` when known, else the task's attribute."""
    if recorded is not None:
        return bool(recorded)
    import task_defs

    return task_defs.task_class(task).keeps_table_points
