"""What the robot can know of a box before it has measured it, from the face it sees and the
catalog it was told, and what its wrist says when a lift out of the pile is stopped.

A top face seen from above (length x width, possibly partly covered) can be the face of those
catalog boxes with a face at least that large (`face_candidates`): they bound how far the box
can hang below the cup (`FaceCandidates.hanging`: the transfers over the source bin keep that,
not the catalog's longest edge, above the pile; with a 30 cm tray in the catalog the TCP was
sent 1.48-1.58 m up over a heaped pile, out of reach) and what it weighs (`weight_n`, the
catalog's masses within `WEIGHT_TOLERANCE`). The retail rule (no SKUs) allows any box: the
longest edge and the rule's own masses.

A lift the wrist stops (the cup's load past `motion.lift_abort_load` of its rating) is judged by
the reading against that weight (`judge_stop`): a box held back by the pile pulls the cup with
more than it weighs, or leaves some of its weight on the pile while its neighbours lever it
("stuck": the face is left for later); a box hanging free on the cup (the pull within its
weight) whose moment alone passed the limit is heavy and held off its centre of mass ("heavy"):
the moment says where that centre lies (m = r x f, the weight straight down: r_x = m_y / W,
r_y = -m_x / W), and the next attempt on that face seals over it and lifts slowly
(`HEAVY_LIFT_SCALE`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.scene.catalog import GRAVITY, WEIGHT_TOLERANCE, Catalog

SEEN_TOLERANCE_M = 0.01  # a face seen is at most this larger than the box's (edge bands, noise)
# a free box's pull reads at least this share of its lowest candidate weight (the rest lies
# on the pile: still resting, levered, not free)
FREE_SHARE = 0.6
HEAVY_LIFT_SCALE = 0.5  # speeds of the lift out of the pile of a heavy box (its retry, a weak hold)
# the peel moment the cup may be expected to hold a box with, as a share of where the lift's
# guard stops (`motion.lift_abort_load` of the cup's rating): beyond, the face waits
# (`perception.picking.Tier.WEAK_HOLD`); beyond `SLOW_SHARE` it is lifted at `HEAVY_LIFT_SCALE`
HOLD_SHARE = 0.75
SLOW_SHARE = 0.6


@dataclass(frozen=True)
class FaceCandidates:
    """The catalog's boxes a face seen can be the top of."""

    hanging: float  # m, the most such a box reaches below the cup (its standing height)
    weight_n: tuple[float, float]  # N, what it can weigh: lowest and highest, the tolerance included
    sizes: tuple[tuple[float, float, float], ...] = ()  # (length, width, height) of each face match
    masses: tuple[float, ...] = ()  # kg, the catalog's, of each

    def reach(self) -> float:
        """m, the farthest its centre of mass can lie from the cup on the face (half its
        diagonal and half its height; the catalog's longest edge where nothing is known)."""
        if not self.sizes:
            return self.hanging
        return max(float(np.hypot(a, b)) / 2 + h / 2 for a, b, h in self.sizes)

    def peel_moment(self, seen: tuple[float, float], off_centre: float, tilt_deg: float) -> float:
        """N m the heaviest candidate would load the cup with, hanging still, sealed `off_centre`
        m from the centre of the face seen (`seen`: length, width) tilted `tilt_deg`: its weight
        times the lever of its centre (the part of the face not seen, where the face seen is
        smaller than it, may put its centre that much further; a tilted box's centre lies half
        its height down the cup's axis). 0 where nothing is known (the retail rule)."""
        lean = np.sin(np.radians(tilt_deg))
        worst = 0.0
        for (a, b, h), mass in zip(self.sizes, self.masses):
            unseen = float(np.hypot(max(0.0, a - seen[0]), max(0.0, b - seen[1]))) / 2
            worst = max(worst, mass * GRAVITY * (off_centre + unseen + h / 2 * lean))
        return worst

    @property
    def heavy_n(self) -> float:
        return self.weight_n[1]


def face_candidates(catalog: Catalog, length: float, width: float, density: float) -> FaceCandidates:
    """The boxes of `catalog` whose top face (any of their three) can be the face seen, `length`
    x `width` m (a partly covered face is seen smaller); all of them where none fits."""
    lo_w, hi_w = 1.0 - WEIGHT_TOLERANCE, 1.0 + WEIGHT_TOLERANCE
    if not catalog.skus:  # the retail rule: any edges, mass = volume x density
        lo, hi = catalog.edge_range
        return FaceCandidates(hi, (lo ** 3 * density * GRAVITY * lo_w, hi ** 3 * density * GRAVITY * hi_w))
    seen = sorted((length, width), reverse=True)
    sizes, masses = [], []
    for sku in catalog.skus:
        mass = sku.mass if sku.mass is not None else float(np.prod(sku.size)) * density
        for up in range(3):
            a, b = sorted((e for k, e in enumerate(sku.size) if k != up), reverse=True)
            if seen[0] <= a + SEEN_TOLERANCE_M and seen[1] <= b + SEEN_TOLERANCE_M:
                sizes.append((a, b, sku.size[up]))
                masses.append(float(mass))
    if not sizes:
        return face_candidates(catalog, 0.0, 0.0, density)
    return FaceCandidates(max(s[2] for s in sizes), (min(masses) * GRAVITY * lo_w, max(masses) * GRAVITY * hi_w),
                          tuple(sizes), tuple(masses))


def peel_share(catalog: Catalog, face_size: tuple[float, float], off_centre: float, tilt_deg: float, density: float,
               stop_moment: float) -> float:
    """The heaviest box a face seen can be would load the cup with this share of the moment the
    lift's guard stops at (`stop_moment`, N m), sealed `off_centre` m from the face's centre
    (`FaceCandidates.peel_moment`)."""
    candidates = face_candidates(catalog, face_size[0], face_size[1], density)
    return candidates.peel_moment(face_size, off_centre, tilt_deg) / stop_moment


@dataclass(frozen=True)
class LiftStop:
    """How the wrist read a lift it stopped (world frame, the box's load on the tool)."""

    force: np.ndarray  # (3,) N
    moment: np.ndarray  # (3,) N m about the cup face

    @property
    def pull(self) -> float:
        """N the box hangs on the tool straight down."""
        return float(-self.force[2])

    def centre_offset(self) -> np.ndarray:
        """World xy from the cup to where the weight acts (the box's centre of mass, if free)."""
        w = max(self.pull, 1e-6)
        return np.array([self.moment[1] / w, -self.moment[0] / w])


def judge_stop(stop: LiftStop, candidates: FaceCandidates) -> tuple[str, str]:
    """("heavy" or "stuck", why): the wrist's reading at a stopped lift against the weight the
    face's candidates can have."""
    lo, hi = candidates.weight_n
    pull = stop.pull
    offset = 1000 * float(np.linalg.norm(stop.centre_offset()))
    if pull > hi + 2.0:
        return "stuck", f"it pulled {pull:.0f} N, more than it can weigh ({hi:.0f} N): held back by the pile"
    if pull < FREE_SHARE * lo:
        return "stuck", f"it pulled {pull:.0f} N of its {lo:.0f}-{hi:.0f} N: still lying on the pile"
    if offset > 1000 * candidates.reach():
        return "stuck", (f"its moment puts its weight ({pull:.0f} N) {offset:.0f} mm off the cup, beyond the box "
                         f"({1000 * candidates.reach():.0f} mm): levered by the pile")
    return "heavy", (f"it hung free ({pull:.0f} N of its {lo:.0f}-{hi:.0f} N) with its weight {offset:.0f} mm "
                     "off the cup")
