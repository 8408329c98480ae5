"""viz_bridge settings: what the holograms look like and how often the node publishes.

Colours are for an additive (optical see-through) display such as HoloLens 2: black is
transparent there and alpha only dims, so every colour is bright, at moderate opacity, and the
viewers draw an outline around each item. Bad values raise ValueError naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import check_range
from common.messages import RGBA

__all__ = ["VizConfig", "CONDITIONS"]

CONDITIONS = ("none", "goal", "goal+trajectory")


@dataclass(frozen=True)
class VizConfig:
    """How the intent holograms are drawn and published."""

    #: The participant's visualization condition (paper): none | goal | goal+trajectory. It can
    #: change between participants (``IntentHolograms.set_condition``, or a TrialEvent's own).
    condition: str = "goal+trajectory"
    #: Sphere diameter as a multiple of the target object's bounding-box diagonal: 1.0 just
    #: encloses the box, 1.15 leaves a visible margin around it.
    sphere_scale: float = 1.15
    #: Goal sphere: cyan, the most legible bright hue on HoloLens 2; 0.35 keeps the object visible.
    sphere_rgba: RGBA = (0.25, 0.9, 1.0, 0.35)
    #: Ghost grippers at the remaining keypoints: bright green, more opaque than the sphere
    #: because they are small.
    ghost_rgba: RGBA = (0.45, 1.0, 0.45, 0.55)
    #: The instruction letter: warm white, nearly opaque (it must be read at a glance).
    letter_rgba: RGBA = (1.0, 0.95, 0.6, 0.95)
    #: Height (m) of the instruction letter, and how far above the table top its centre floats,
    #: over the middle of the table's far half (behind the objects, in the operator's view).
    letter_height: float = 0.12
    letter_above_table: float = 0.45
    #: A full keyframe this often (Hz), so a viewer that joins late catches up within a second.
    keyframe_hz: float = 1.0
    #: An AssistPlan older than this (s of wall time) is gone: the arbiter died or stopped, so
    #: the sphere and ghosts go (the robot falls back to teleoperation too).
    plan_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(f"condition: {self.condition!r} is not one of {', '.join(CONDITIONS)}")
        check_range("sphere_scale", self.sphere_scale, 0.5, 5.0)
        check_range("letter_height", self.letter_height, 0.01, 1.0)
        check_range("letter_above_table", self.letter_above_table, 0.0, 2.0)
        check_range("keyframe_hz", self.keyframe_hz, 0.0, 100.0, low_open=True)
        check_range("plan_timeout_s", self.plan_timeout_s, 0.0, 60.0, low_open=True)
        for name in ("sphere_rgba", "ghost_rgba", "letter_rgba"):
            rgba = getattr(self, name)
            if len(rgba) != 4:
                raise ValueError(f"{name}: {rgba!r} must be four numbers (r, g, b, a)")
            for channel, value in zip("rgba", rgba):
                check_range(f"{name}.{channel}", value, 0.0, 1.0)
            if max(rgba[:3]) < 0.5:  # dark: invisible on an additive display
                raise ValueError(
                    f"{name}: {rgba!r} is dark; an additive display shows it as transparent "
                    "(allowed: brightest channel >= 0.5)"
                )
