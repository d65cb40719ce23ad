"""Relative pose of two robots' occupancy maps with no initial guess.

Two robots that share no frame each hold a tri-state map (−1 unknown, 0 free, 1 occupied) in
their own frame. :func:`register` finds ``T_a_b``, the transform taking map ``b``'s frame into
map ``a``'s, in three stages:

1. **Global search** (coarse lattice): for every rotation on a fixed step, ``b``'s occupied and
   free layers are rotated (``cv2.warpAffine``) and correlated with ``a``'s layers over all
   translations at once (FFT, ``scipy.fft``): occupied-on-near-occupied scores, occupied-on-free
   and free-on-occupied cost. The best peaks over all rotations are the hypotheses.
2. **Local refinement**: each hypothesis is refined by point-to-point ICP on the occupied cell
   centres at full resolution (``scipy.spatial.cKDTree`` correspondences, the rotation of each
   step from ``scipy.spatial.transform.Rotation.align_vectors``).
3. **Verification**: the refined hypotheses are scored on the full lattice. Each occupied cell
   of either map in the overlap counts by how near the other map's nearest occupied cell lies
   (a Gaussian of the distance transform, ``cv2.distanceTransform``: a wall one robot saw a cell
   off still counts), and each occupied cell on the other's free space costs. Only hypotheses
   that overlap enough compete (two walls laid back to back, their known sides facing away,
   match cell for cell but explain nothing else). The best is accepted only if it matches
   enough wall, agrees enough, puts few occupied cells on the other's free space, and clearly
   beats the best *distinct* alternative: a symmetric corridor or room gives two equally good
   transforms and is refused rather than guessed.

The result carries the measures and a confidence in 0..1. Pure numpy/OpenCV/SciPy, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import fft, ndimage
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from usar_swarm.base import se2

UNKNOWN, FREE, OCCUPIED = -1, 0, 1


@dataclass(frozen=True)
class Submap:
    """A tri-state map in its robot's own frame: cell (r, c) spans
    ``origin + (c, r) * resolution`` to one cell further."""

    state: np.ndarray  # (rows, cols) int8
    origin: tuple[float, float]
    resolution: float

    def __post_init__(self) -> None:
        if self.state.ndim != 2:
            raise ValueError(f"submap state must be 2-D, got shape {self.state.shape}")
        if not self.resolution > 0:
            raise ValueError(f"submap resolution must be > 0, got {self.resolution}")

    def pixel_to_metric(self) -> np.ndarray:
        """3x3: cell (col, row) index → metric (x, y) of the cell centre."""
        r = self.resolution
        return np.array(
            [[r, 0, self.origin[0] + 0.5 * r], [0, r, self.origin[1] + 0.5 * r], [0, 0, 1]]
        )

    def occupied_xy(self) -> np.ndarray:
        rows, cols = np.nonzero(self.state == OCCUPIED)
        return se2.apply(self.pixel_to_metric(), np.column_stack([cols, rows]))

    def cropped(self, margin: int = 2) -> Submap:
        """The bounding box of the known cells (plus ``margin``); unchanged if none known."""
        rows, cols = np.nonzero(self.state != UNKNOWN)
        if rows.size == 0:
            return self
        r0, c0 = max(rows.min() - margin, 0), max(cols.min() - margin, 0)
        r1 = min(rows.max() + margin + 1, self.state.shape[0])
        c1 = min(cols.max() + margin + 1, self.state.shape[1])
        ox = self.origin[0] + c0 * self.resolution
        oy = self.origin[1] + r0 * self.resolution
        return Submap(self.state[r0:r1, c0:c1], (ox, oy), self.resolution)


@dataclass(frozen=True)
class RegistrationConfig:
    coarse_resolution_m: float = 0.2
    angle_step_deg: float = 3.0
    conflict_weight: float = 1.0  # cost of occupied-on-free against a hit's score
    peaks_per_angle: int = 2
    hypotheses: int = 8  # refined with ICP
    icp_iterations: int = 30
    icp_max_distance_m: tuple[float, float] = (0.6, 0.15)  # first and last iteration
    distinct_m: float = 1.0  # hypotheses further apart than this (or distinct_deg) compete
    distinct_deg: float = 10.0
    agree_radius_cells: int = 1
    near_sigma_cells: float = 1.0  # an occupied cell this far from the other's scores e^-1/2
    conflict_cost: float = 2.0  # an occupied cell on the other's free space, against a match
    # Acceptance
    min_overlap_m2: float = 8.0
    min_overlap_share: float = 0.15
    min_occupied_agreement: float = 0.6
    max_conflict: float = 0.05
    min_matched_m: float = 20.0  # wall both maps hold (a few metres line up many ways)
    max_occupied_conflict: float = 0.2  # of either map's occupied cells, share on free
    max_ambiguity: float = 0.8  # second-best distinct score / best score


@dataclass(frozen=True)
class Verification:
    """How well ``b`` laid over ``a`` by one transform agrees with it."""

    overlap_cells: int
    overlap_share: float  # of the smaller map's known cells
    occupied_agreement: float  # occupied cells of either map with an occupied match nearby
    conflict: float  # share of overlap where one map says occupied, the other free
    matched_m: float  # length of wall (m) both maps hold within a cell or two of each other
    occupied_conflict: float  # of either map's occupied cells in the overlap, most on free
    score: float  # occupied cells by nearness − conflicts: what hypotheses compete on


@dataclass(frozen=True)
class Match:
    """The outcome of one registration: accepted or not, and why."""

    accepted: bool
    reason: str  # "ok" or what failed
    transform: np.ndarray  # T_a_b, 3x3 (best hypothesis even when refused)
    confidence: float
    verification: Verification
    ambiguity: float  # second-best distinct score / best (0: no rival)
    rivals: list[np.ndarray] = field(default_factory=list)


def register(a: Submap, b: Submap, config: RegistrationConfig | None = None) -> Match:
    """``T_a_b`` between two tri-state maps of possibly different lattices, no guess needed."""
    cfg = config or RegistrationConfig()
    if abs(a.resolution - b.resolution) > 1e-9:
        raise ValueError(f"maps differ in resolution: {a.resolution} vs {b.resolution}")
    a, b = a.cropped(), b.cropped()
    pts_a, pts_b = a.occupied_xy(), b.occupied_xy()
    if len(pts_a) < 10 or len(pts_b) < 10:
        return _refused("too few occupied cells", np.eye(3))
    # Global search over rotations and translations on the coarse lattice
    coarse = global_hypotheses(a, b, cfg)
    # Refine each hypothesis locally, verify on the full lattice
    tree = cKDTree(pts_a)
    refined = []
    for t0 in coarse:
        t = icp(tree, pts_a, pts_b, t0, cfg)
        refined.append((verify(a, b, t, cfg), t))
    refined.sort(key=lambda vt: -vt[0].score)
    # Only a transform that overlaps enough competes: a sliver where two walls lie on each
    # other (their known sides facing away) is no match, however much wall it lays on wall
    overlapping = [(v, t) for v, t in refined if _overlap_refusal(v, a.resolution, cfg) == "ok"]
    best_v, best_t = (overlapping or refined)[0]
    # A rival is a distinct transform that would pass on its own
    rivals = [
        (v, t)
        for v, t in refined
        if not _same(best_t, t, cfg) and _refusal(v, 0.0, a.resolution, cfg) == "ok"
    ]
    second = rivals[0][0].score if rivals else 0.0
    ambiguity = max(second, 0.0) / best_v.score if best_v.score > 0 else 1.0
    # Accept only a clear, well-overlapping, agreeing match
    reason = _refusal(best_v, ambiguity, a.resolution, cfg)
    confidence = 0.0
    if reason == "ok":
        confidence = float(
            np.clip(best_v.occupied_agreement, 0, 1)
            * (1.0 - ambiguity)
            * min(1.0, best_v.overlap_share / 0.5)
            * (1.0 - best_v.conflict / cfg.max_conflict * 0.5)
        )
    return Match(
        accepted=reason == "ok",
        reason=reason,
        transform=best_t,
        confidence=confidence,
        verification=best_v,
        ambiguity=float(ambiguity),
        rivals=[t for _, t in rivals],
    )


def _refused(reason: str, t: np.ndarray) -> Match:
    empty = Verification(0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    return Match(False, reason, t, 0.0, empty, 1.0)


def _overlap_refusal(v: Verification, resolution: float, cfg: RegistrationConfig) -> str:
    if v.overlap_cells * resolution**2 < cfg.min_overlap_m2:
        return "overlap too small"
    if v.overlap_share < cfg.min_overlap_share:
        return "overlap share too small"
    return "ok"


def _refusal(v: Verification, ambiguity: float, resolution: float, cfg: RegistrationConfig) -> str:
    if (reason := _overlap_refusal(v, resolution, cfg)) != "ok":
        return reason
    if v.matched_m < cfg.min_matched_m:
        return "too little structure matched"
    if v.occupied_agreement < cfg.min_occupied_agreement:
        return "occupied cells disagree"
    if v.conflict > cfg.max_conflict or v.occupied_conflict > cfg.max_occupied_conflict:
        return "free and occupied conflict"
    if ambiguity > cfg.max_ambiguity:
        return "ambiguous"
    return "ok"


def _same(t1: np.ndarray, t2: np.ndarray, cfg: RegistrationConfig) -> bool:
    dt, dr = se2.difference(t1, t2)
    return dt <= cfg.distinct_m and dr <= math.radians(cfg.distinct_deg)


# ---------------------------------------------------------------------------- global search


def _coarse_layers(m: Submap, res: float) -> tuple[np.ndarray, np.ndarray, Submap]:
    """Occupied and free masks (float32) on a lattice of ``res``: a coarse cell is occupied if
    any fine cell is, free if any is free and none occupied."""
    k = max(1, round(res / m.resolution))
    rows, cols = m.state.shape
    pr, pc = (-rows) % k, (-cols) % k
    state = np.pad(m.state, ((0, pr), (0, pc)), constant_values=UNKNOWN)
    blocks = state.reshape(state.shape[0] // k, k, state.shape[1] // k, k)
    occ = (blocks == OCCUPIED).any(axis=(1, 3))
    free = (blocks == FREE).any(axis=(1, 3)) & ~occ
    coarse = Submap(
        np.where(occ, 1, np.where(free, 0, -1)).astype(np.int8), m.origin, m.resolution * k
    )
    return occ.astype(np.float32), free.astype(np.float32), coarse


def global_hypotheses(a: Submap, b: Submap, cfg: RegistrationConfig) -> list[np.ndarray]:
    """The best ``T_a_b`` candidates over all rotations, by coarse correlation score."""
    occ_a, free_a, ca = _coarse_layers(a, cfg.coarse_resolution_m)
    occ_b, free_b, cb = _coarse_layers(b, cfg.coarse_resolution_m)
    # a's layers: reward near its occupied cells, cost on its confidently free cells
    near = cv2.GaussianBlur(occ_a, (0, 0), sigmaX=0.8)
    near = np.minimum(near / max(float(near.max()), 1e-6) * 2.0, 1.0)
    free_core = cv2.erode(free_a, np.ones((3, 3), np.uint8))
    reward = near - cfg.conflict_weight * free_core
    # b's layers rotate about their centre inside a canvas that holds every rotation
    hb, wb = occ_b.shape
    side = math.ceil(math.hypot(hb, wb)) + 2
    fshape = [fft.next_fast_len(occ_a.shape[i] + side) for i in range(2)]
    f_reward = fft.rfft2(reward, s=fshape)
    f_occ_a = fft.rfft2(occ_a, s=fshape)
    centre_b = se2.se2(-(wb - 1) / 2, -(hb - 1) / 2, 0.0)
    centre_canvas = se2.se2((side - 1) / 2, (side - 1) / 2, 0.0)
    peaks: list[tuple[float, np.ndarray]] = []
    nms = max(3, round(cfg.distinct_m / cfg.coarse_resolution_m) * 2 + 1)
    for deg in np.arange(0.0, 360.0, cfg.angle_step_deg):
        w = centre_canvas @ se2.se2(0, 0, math.radians(deg)) @ centre_b  # b pixel → canvas
        rot_occ = cv2.warpAffine(occ_b, w[:2], (side, side), flags=cv2.INTER_LINEAR)
        rot_free = cv2.warpAffine(free_b, w[:2], (side, side), flags=cv2.INTER_LINEAR)
        # Circular correlation: score[k] = Σ reward[n+k]·occ_b[n] − w Σ occ_a[n+k]·free_b[n]
        score = fft.irfft2(
            f_reward * np.conj(fft.rfft2(rot_occ, s=fshape))
            - cfg.conflict_weight * f_occ_a * np.conj(fft.rfft2(rot_free, s=fshape)),
            s=fshape,
        )
        local = (score == ndimage.maximum_filter(score, size=nms, mode="wrap")) & (score > 0)
        idx = np.flatnonzero(local)
        if idx.size == 0:
            continue
        top = idx[np.argsort(score.ravel()[idx])[-cfg.peaks_per_angle :]]
        for flat in top:
            ky, kx = np.unravel_index(flat, score.shape)
            # Shifts past a's extent are the negative ones (the padding keeps them apart)
            ky = ky - fshape[0] if ky >= occ_a.shape[0] else ky
            kx = kx - fshape[1] if kx >= occ_a.shape[1] else kx
            # canvas pixel n ↦ a pixel n + k
            t_pix = se2.se2(float(kx), float(ky), 0.0) @ w
            t = ca.pixel_to_metric() @ t_pix @ np.linalg.inv(cb.pixel_to_metric())
            peaks.append((float(score.ravel()[flat]), t))
    peaks.sort(key=lambda st: -st[0])
    chosen: list[np.ndarray] = []
    for _, t in peaks:
        if not any(_same(t, u, cfg) for u in chosen):
            chosen.append(t)
        if len(chosen) == cfg.hypotheses:
            break
    return chosen or [np.eye(3)]


# ---------------------------------------------------------------------------- local refinement


def icp(
    tree: cKDTree, pts_a: np.ndarray, pts_b: np.ndarray, t0: np.ndarray, cfg: RegistrationConfig
) -> np.ndarray:
    """Point-to-point ICP of ``pts_b`` onto ``pts_a`` from ``t0``, with a shrinking gate."""
    t = t0.copy()
    d0, d1 = cfg.icp_max_distance_m
    n = cfg.icp_iterations
    for i in range(n):
        gate = d0 + (d1 - d0) * i / max(n - 1, 1)
        moved = se2.apply(t, pts_b)
        dist, idx = tree.query(moved, distance_upper_bound=gate)
        ok = np.isfinite(dist)
        if ok.sum() < 6:
            break
        src, dst = moved[ok], pts_a[idx[ok]]
        # Best rotation of the centred pairs, then the translation between centroids
        cs, cd = src.mean(axis=0), dst.mean(axis=0)
        z = np.zeros((len(src), 1))
        rot, _ = Rotation.align_vectors(np.hstack([dst - cd, z]), np.hstack([src - cs, z]))
        yaw = float(rot.as_euler("xyz")[2])
        step = se2.se2(0, 0, yaw)
        step[:2, 2] = cd - step[:2, :2] @ cs
        t = step @ t
        if abs(yaw) < 1e-5 and np.linalg.norm(step[:2, 2]) < 1e-4:
            break
    return t


# ---------------------------------------------------------------------------- verification


def warp_into(a: Submap, b: Submap, t_a_b: np.ndarray) -> np.ndarray:
    """``b``'s tri-state resampled (nearest) onto ``a``'s lattice through ``T_a_b``."""
    # a pixel → b pixel: inv(M_b) · inv(T_a_b) · M_a
    m = np.linalg.inv(b.pixel_to_metric()) @ se2.inverse(t_a_b) @ a.pixel_to_metric()
    src = (b.state.astype(np.int16) + 1).astype(np.uint8)  # 0 unknown, 1 free, 2 occupied
    out = cv2.warpAffine(
        src,
        m[:2],
        (a.state.shape[1], a.state.shape[0]),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(np.int8) - 1


def verify(a: Submap, b: Submap, t_a_b: np.ndarray, cfg: RegistrationConfig) -> Verification:
    """Overlap and agreement of ``b`` laid over ``a`` by ``T_a_b``."""
    wb = warp_into(a, b, t_a_b)
    sa = a.state
    both = (sa != UNKNOWN) & (wb != UNKNOWN)
    overlap = int(both.sum())
    known_b = int((b.state != UNKNOWN).sum())
    known_a = int((sa != UNKNOWN).sum())
    share = overlap / max(min(known_a, known_b), 1)
    occ_a, occ_b = (sa == OCCUPIED) & both, (wb == OCCUPIED) & both
    # Cells to the nearest occupied cell of each map; "near": within the agreement square
    dist_a, dist_b = _distance_to_occupied(sa), _distance_to_occupied(wb)
    reach = cfg.agree_radius_cells * math.sqrt(2) + 1e-3
    near_a, near_b = dist_a <= reach, dist_b <= reach
    agree = int((occ_a & near_b).sum() + (occ_b & near_a).sum())
    n_occ = int(occ_a.sum() + occ_b.sum())
    on_free_a = int(((sa == FREE) & occ_b & ~near_a).sum())  # b's occupied on a's free
    on_free_b = int(((wb == FREE) & occ_a & ~near_b).sum())
    conflicts = on_free_a + on_free_b
    occupied_conflict = max(
        on_free_a / max(int(occ_b.sum()), 1), on_free_b / max(int(occ_a.sum()), 1)
    )
    # Each occupied cell counts by how near the other map's nearest occupied cell lies (a wall
    # seen a cell off by either robot still counts)
    nearness = float(_closeness(dist_b[occ_a], cfg).sum() + _closeness(dist_a[occ_b], cfg).sum())
    return Verification(
        overlap_cells=overlap,
        overlap_share=float(share),
        occupied_agreement=agree / n_occ if n_occ else 0.0,
        conflict=conflicts / overlap if overlap else 1.0,
        matched_m=nearness / 2 * a.resolution,
        occupied_conflict=float(occupied_conflict),
        score=nearness - cfg.conflict_cost * conflicts,
    )


def _distance_to_occupied(state: np.ndarray) -> np.ndarray:
    """Euclidean distance (cells) from every cell to the nearest occupied one."""
    if not (state == OCCUPIED).any():
        return np.full(state.shape, np.inf, np.float32)
    return cv2.distanceTransform(
        (state != OCCUPIED).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )


def _closeness(dist: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    """1 on the cell, a Gaussian of the distance (cells), 0 past the cutoff."""
    sigma = cfg.near_sigma_cells
    return np.where(dist <= 3.0 * sigma, np.exp(-0.5 * (dist / sigma) ** 2), 0.0)
