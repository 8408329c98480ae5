"""What the simulated operator sees in the headset: the holograms, applied like a viewer does.

``HeadsetView`` applies ``HologramScene`` messages in order with ``visualization_msgs/Marker``
semantics (``services/viz_bridge/holograms.py`` sends them): ``add`` creates or replaces the
item ``(ns, id)``, ``delete`` removes it, ``deleteall`` removes every item of its namespace;
a keyframe is a deleteall of each namespace followed by the whole set, so applying it gives
the same view whatever was held before. An item with ``lifetime_s > 0`` disappears that long
after it was applied, in the caller's clock (``now_ns``: the simulated operator passes the
message time of the newest RobotState it has seen).

It answers what a person reads off the display, nothing else:

- ``sphere()``: the goal sphere, if one is shown; ``sphere_object(object_positions)``: which
  object it is around, by position (the object whose centre lies nearest the sphere's centre,
  within its radius), as a person sees it, not by the item's label;
- ``ghosts()``: the ghost grippers' poses in the order of their ids (the keypoint index in the
  grasp the assistant follows: next first, the grasp pose last);
- ``instruction()``: the instructed letter, if shown.

Pure: no I/O, no clock of its own.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from common.messages import Hologram, HologramScene, Pose

__all__ = ["HeadsetView", "GOAL", "GHOSTS", "INSTRUCTION"]

# The viz bridge's namespaces (services/viz_bridge/holograms.py), repeated here so that the
# operator does not import the bridge: it only knows the display's conventions.
GOAL, GHOSTS, INSTRUCTION = "goal", "ghosts", "instruction"

Key = tuple[str, int]


class HeadsetView:
    """The holograms a viewer holds after applying every HologramScene given so far."""

    def __init__(self) -> None:
        self.items: dict[Key, Hologram] = {}
        self._expires: dict[Key, int] = {}
        self.trial_id = 0
        self.condition = "none"  # as labelled by the sender; the operator's decisions never read it
        self.applied = 0

    def clear(self) -> None:
        """Forget everything (a headset restarted)."""
        self.items.clear()
        self._expires.clear()

    def apply(self, scene: HologramScene, now_ns: int = 0) -> None:
        """Apply one HologramScene's items in order (changes or a keyframe)."""
        for h in scene.items:
            key = (h.ns, h.id)
            if h.action == "deleteall":
                for k in [k for k in self.items if k[0] == h.ns]:
                    self._drop(k)
            elif h.action == "delete":
                self._drop(key)
            else:
                self.items[key] = h
                if h.lifetime_s > 0:
                    self._expires[key] = now_ns + int(h.lifetime_s * 1e9)
                else:
                    self._expires.pop(key, None)
        self.trial_id, self.condition = scene.trial_id, scene.condition
        self.applied += 1

    def _drop(self, key: Key) -> None:
        self.items.pop(key, None)
        self._expires.pop(key, None)

    def expire(self, now_ns: int) -> None:
        """Remove items whose lifetime has run out by ``now_ns``."""
        for key in [k for k, t in self._expires.items() if t <= now_ns]:
            self._drop(key)

    # --- what is shown ---
    def shown(self, ns: str) -> list[Hologram]:
        """The items of namespace ``ns``, by id."""
        return [h for (n, _), h in sorted(self.items.items()) if n == ns]

    def sphere(self) -> Hologram | None:
        spheres = [h for h in self.shown(GOAL) if h.kind == "sphere"]
        return spheres[0] if spheres else None

    def sphere_object(self, object_positions: Mapping[str, object]) -> str | None:
        """The object the sphere is around: the one whose centre is nearest the sphere's centre,
        if within the sphere's radius; None if no sphere is shown or it encloses no object."""
        s = self.sphere()
        if s is None or not object_positions:
            return None
        centre = np.asarray(s.pose.position, float)
        best, best_d = None, float("inf")
        for obj, pos in object_positions.items():
            d = float(np.linalg.norm(np.asarray(pos.position if isinstance(pos, Pose) else pos, float) - centre))
            if d < best_d:
                best, best_d = obj, d
        return best if best_d <= 0.5 * max(s.scale) else None

    def ghosts(self) -> list[Pose]:
        """The ghost grippers' poses in keypoint order (next first, the grasp pose last)."""
        return [h.pose for h in self.shown(GHOSTS) if h.kind == "gripper"]

    def ghost_ids(self) -> list[int]:
        return [h.id for h in self.shown(GHOSTS) if h.kind == "gripper"]

    def instruction(self) -> str | None:
        letters = [h.text for h in self.shown(INSTRUCTION) if h.kind == "text"]
        return letters[0] if letters else None

    @property
    def empty(self) -> bool:
        """Nothing assistance-related is shown (the instruction letter does not count)."""
        return self.sphere() is None and not self.ghosts()
