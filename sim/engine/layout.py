"""Named layout of the evader observation vector (prisoner_escape.md §12, narco_interdiction.md §3.5)."""

from __future__ import annotations

from dataclasses import dataclass

from ..domains.config import DomainConfig


@dataclass(frozen=True)
class ObservationLayout:
    """Ordered (name, size) blocks; ``slice(name)`` locates a block in the vector."""

    blocks: tuple[tuple[str, int], ...]

    @classmethod
    def for_domain(cls, cfg: DomainConfig, waypoints: bool, num_cameras_known: int | None = None) -> ObservationLayout:
        """The observation's blocks; known cameras default to the config's (seeded layouts are all unknown)."""
        if num_cameras_known is None:
            num_cameras_known = len(cfg.cameras_known)
        blocks: list[tuple[str, int]] = [("time", 1)]
        if num_cameras_known:
            blocks.append(("known_cameras", 2 * num_cameras_known))
        for h in range(cfg.n_known_drawn + cfg.n_unknown_drawn):
            blocks.append((f"hideout_{h}", 3))  # known flag, dx, dy
        for k in range(len(cfg.circles)):
            blocks.append((f"obstacle_{k}", 2))
        blocks += [("position", 2), ("last_action", 2)]
        for p in cfg.pursuers:
            blocks.append((p.name, 4))  # dx, dy, vx, vy
        if waypoints:
            blocks.append(("waypoint", 2))
        blocks.append(("visibility", 1))
        if cfg.land_rays:
            blocks.append(("land_rays", cfg.land_rays))
        return cls(tuple(blocks))

    @property
    def size(self) -> int:
        return sum(n for _, n in self.blocks)

    def slice(self, name: str) -> slice:
        start = 0
        for block, n in self.blocks:
            if block == name:
                return slice(start, start + n)
            start += n
        raise KeyError(f"no block {name!r} in the observation; blocks: {[b for b, _ in self.blocks]}")
