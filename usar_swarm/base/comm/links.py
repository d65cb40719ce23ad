"""Link models: which directed radio links i→j are up, and why the others are down.

The world evaluates a link model at the link-table rate. It gives antenna positions and, for
the pairs the model asks about (:meth:`LinkModel.candidate_pairs`), the number of walls and
obstacles the segment i–j crosses, found with ray tests. The model answers with a
:class:`LinkTable`. Models live in a registry keyed by ``CommConfig.model``:

- ``connected``: every link up (the reference for what a radio costs);
- ``disk_los`` (the seed): distance ≤ range and nothing in the line of sight;
- ``made_net`` (MADE-Net's communication success probability): disk_los, and each exchange
  succeeds with ``success_prob``; a failed exchange blocks the link for ``dropout_steps``
  further evaluations;
- ``path_loss`` (log-distance with obstacle attenuation and log-normal shadowing, as in DARPA
  SubT's comm models): up when the received power clears the receive threshold.

A down link carries one cause, the first that holds in this order: ``range`` (too far even in
free space), ``occlusion`` (the obstacles in the way), ``injected`` (a scenario event; only
counted when physics would have let the packet through), ``loss`` (the model's random loss).
So the causes of a table split its down links without double counting. What a scenario itself
took down is in the table's ``injected`` mask, whatever cause comes first: a partition between
two robots out of range anyway has cause ``range`` and is still in the mask.
Links are directed, but every model is symmetric unless built with ``symmetric=False``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from usar_swarm.base.comm.scenario import Effects
from usar_swarm.base.config.models import CommConfig

CAUSES: tuple[str, ...] = ("ok", "range", "occlusion", "loss", "injected")
OK, RANGE, OCCLUSION, LOSS, INJECTED = range(len(CAUSES))
CAUSE_CODE: dict[str, int] = {name: code for code, name in enumerate(CAUSES)}
_EPS_M = 1e-9  # a link at exactly range_m is in range despite float rounding


class OpenLink:
    """Proof that a link table held the link src→dst up; only :class:`LinkTable` makes one.

    The radio needs one of these to deliver a packet, so delivering over a down link cannot
    be written by accident.
    """

    __slots__ = ("src", "dst", "stamp")
    _key = object()

    def __init__(self, key: object, src: str, dst: str, stamp: float) -> None:
        if key is not OpenLink._key:
            raise TypeError("only LinkTable.open_link makes an OpenLink")
        self.src, self.dst, self.stamp = src, dst, stamp


@dataclass(frozen=True)
class LinkTable:
    """Link states at one time. ``cause[i, j]`` is a code into :data:`CAUSES`.

    ``up`` is derived from ``cause`` (``ok`` off the diagonal), so the two cannot disagree.
    The diagonal is never up: a robot does not talk to itself over the radio. The arrays are
    read-only so that a table cannot change after the radio has checked it.
    """

    names: tuple[str, ...]
    cause: np.ndarray
    stamp: float
    rssi_dbm: np.ndarray | None = None
    distance_m: np.ndarray | None = None
    injected: np.ndarray | None = None
    """(N,N) bool: links an active scenario event held down, whatever their cause (None: no
    event was active)."""
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.names)
        cause = np.array(self.cause, dtype=np.int8)
        if cause.shape != (n, n):
            raise ValueError(f"cause has shape {cause.shape}, expected {(n, n)}")
        if cause.size and (cause.min() < 0 or cause.max() >= len(CAUSES)):
            raise ValueError("cause codes must index CAUSES")
        np.fill_diagonal(cause, OK)
        cause.setflags(write=False)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "cause", cause)
        object.__setattr__(self, "_index", {name: i for i, name in enumerate(self.names)})
        if len(self._index) != n:
            raise ValueError("robot names must be unique")
        for extra in ("rssi_dbm", "distance_m"):
            value = getattr(self, extra)
            if value is not None:
                value = np.array(value, dtype=float)
                value.setflags(write=False)
                object.__setattr__(self, extra, value)
        if self.injected is not None:
            injected = np.array(self.injected, dtype=bool)
            if injected.shape != (n, n):
                raise ValueError(f"injected has shape {injected.shape}, expected {(n, n)}")
            np.fill_diagonal(injected, False)
            if np.any((cause == INJECTED) & ~injected):
                raise ValueError("a link with cause 'injected' is missing from the injected mask")
            injected.setflags(write=False)
            object.__setattr__(self, "injected", injected)

    @property
    def up(self) -> np.ndarray:
        """(N,N) bool: link i→j is up."""
        up = self.cause == OK
        np.fill_diagonal(up, False)
        return up

    def index(self, name: str) -> int | None:
        return self._index.get(name)

    def cause_of(self, src: str, dst: str) -> str:
        """Cause name of link src→dst; ``unknown`` when either robot is not in the table."""
        i, j = self._index.get(src), self._index.get(dst)
        if i is None or j is None or i == j:
            return "unknown"
        return CAUSES[self.cause[i, j]]

    def injected_on(self, src: str, dst: str) -> bool:
        """True when a scenario event held src→dst down in this table (whatever its cause)."""
        i, j = self._index.get(src), self._index.get(dst)
        if self.injected is None or i is None or j is None:
            return False
        return bool(self.injected[i, j])

    def open_link(self, src: str, dst: str) -> OpenLink | None:
        """An :class:`OpenLink` when src→dst is up, else ``None``."""
        if self.cause_of(src, dst) != "ok":
            return None
        return OpenLink(OpenLink._key, src, dst, self.stamp)

    def neighbours(self, name: str) -> list[str]:
        """Robots that ``name`` can currently send to."""
        i = self._index.get(name)
        if i is None:
            return []
        return [self.names[j] for j in np.flatnonzero(self.up[i])]

    def counts(self) -> dict[str, int]:
        """Directed links per cause (diagonal excluded)."""
        off = ~np.eye(len(self.names), dtype=bool)
        codes = np.bincount(self.cause[off].astype(int), minlength=len(CAUSES))
        return {name: int(c) for name, c in zip(CAUSES, codes, strict=True)}


def occlusion_matrix(n: int, pairs: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(N,N) int occlusion counts from ray-test results for unordered ``pairs`` (K,2)."""
    occ = np.zeros((n, n), dtype=np.int32)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    counts = np.asarray(counts, dtype=np.int32).reshape(-1)
    occ[pairs[:, 0], pairs[:, 1]] = counts
    occ[pairs[:, 1], pairs[:, 0]] = counts
    return occ


def distances(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def _pairs_within(positions: np.ndarray, reach_m: float) -> np.ndarray:
    d = distances(positions)
    i, j = np.triu_indices(len(d), k=1)
    keep = d[i, j] <= reach_m + _EPS_M
    return np.stack([i[keep], j[keep]], axis=1)


class _PairState:
    """Per-pair model state (N,N) that survives robots joining, leaving or reordering."""

    def __init__(self, fill: float, dtype: type) -> None:
        self.fill, self.dtype = fill, dtype
        self.names: tuple[str, ...] = ()
        self.values: np.ndarray = np.zeros((0, 0), dtype=dtype)

    def for_names(self, names: Sequence[str]) -> np.ndarray:
        names = tuple(names)
        if names != self.names:
            n = len(names)
            values: np.ndarray = np.full((n, n), self.fill, dtype=self.dtype)
            old = {name: k for k, name in enumerate(self.names)}
            idx = [(k, old[name]) for k, name in enumerate(names) if name in old]
            if idx:
                new_i, old_i = (np.array(a) for a in zip(*idx, strict=True))
                values[np.ix_(new_i, new_i)] = self.values[np.ix_(old_i, old_i)]
            self.names, self.values = names, values
        return self.values


class LinkModel(ABC):
    """A link model. ``evaluate`` is called in time order; models may keep per-pair state."""

    def __init__(self, config: CommConfig, *, seed: int = 0, symmetric: bool = True) -> None:
        self.config = config
        self.symmetric = symmetric
        self.rng = np.random.default_rng(seed)
        self._evaluations = 0

    @property
    @abstractmethod
    def reach_m(self) -> float:
        """No link is up beyond this distance, whatever the occlusions."""

    def candidate_pairs(self, positions: np.ndarray) -> np.ndarray:
        """(K,2) unordered pairs i<j the world must ray-test; others may be left at 0."""
        return _pairs_within(positions, self.reach_m)

    def evaluate(
        self,
        *,
        t: float,
        names: Sequence[str],
        positions: np.ndarray,
        occlusions: np.ndarray | None = None,
        effects: Effects | None = None,
    ) -> LinkTable:
        """The link table at time ``t``."""
        n = len(names)
        positions = np.asarray(positions, dtype=float).reshape(n, -1)
        occ = np.zeros((n, n), dtype=np.int32) if occlusions is None else np.asarray(occlusions)
        if occ.shape != (n, n):
            raise ValueError(f"occlusions has shape {occ.shape}, expected {(n, n)}")
        if self.symmetric:
            occ = np.maximum(occ, occ.T)
        # Physical link budget: range and occlusion
        d = distances(positions)
        cause, rssi = self._physical(t=t, d=d, occ=occ, names=names)
        # Injected effects: the cause on links physics would allow, the mask on all
        injected = None
        if effects is not None and effects.active:
            blocked = effects.blocked(names, positions)
            if effects.extra_loss > 0.0:
                blocked |= self._draw(n) < effects.extra_loss
            cause[((cause == OK) | (cause == LOSS)) & blocked] = INJECTED
            injected = blocked
        # The model's own random loss
        self._loss(cause=cause, names=names)
        self._evaluations += 1
        np.fill_diagonal(cause, OK)
        return LinkTable(
            names=tuple(names), cause=cause, stamp=t, rssi_dbm=rssi, distance_m=d, injected=injected
        )

    @abstractmethod
    def _physical(
        self, *, t: float, d: np.ndarray, occ: np.ndarray, names: Sequence[str]
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Cause codes (ok/range/occlusion/loss) and optional received power."""

    def _loss(self, *, cause: np.ndarray, names: Sequence[str]) -> None:
        """Random loss applied last, in place; none by default."""
        del cause, names

    def _draw(self, n: int) -> np.ndarray:
        """Uniform draws per directed link, mirrored when the model is symmetric."""
        u = self.rng.random((n, n))
        if self.symmetric:
            u = np.triu(u, 1) + np.triu(u, 1).T
        return u

    def _normal(self, n: int) -> np.ndarray:
        z = self.rng.standard_normal((n, n))
        if self.symmetric:
            z = np.triu(z, 1) + np.triu(z, 1).T
        return z


LINK_MODELS: dict[str, type[LinkModel]] = {}


def register_link_model(name: str) -> Callable[[type[LinkModel]], type[LinkModel]]:
    def wrap(cls: type[LinkModel]) -> type[LinkModel]:
        if name in LINK_MODELS:
            raise ValueError(f"link model {name!r} registered twice")
        LINK_MODELS[name] = cls
        return cls

    return wrap


def make_link_model(config: CommConfig, *, seed: int = 0, symmetric: bool = True) -> LinkModel:
    """The link model that ``config.model`` names, seeded."""
    try:
        cls = LINK_MODELS[config.model]
    except KeyError:
        raise ValueError(
            f"unknown link model {config.model!r} (known: {', '.join(sorted(LINK_MODELS))})"
        ) from None
    return cls(config, seed=seed, symmetric=symmetric)


@register_link_model("disk_los")
class DiskLos(LinkModel):
    """The seed's rule: in range and in line of sight."""

    @property
    def reach_m(self) -> float:
        return self.config.range_m

    def _physical(self, *, t, d, occ, names):
        cause = np.full(d.shape, OK, dtype=np.int8)
        cause[occ > 0] = OCCLUSION
        cause[d > self.config.range_m + _EPS_M] = RANGE
        return cause, None


@register_link_model("connected")
class Connected(LinkModel):
    """Every link up, always: the reference a radio model's cost is measured against."""

    @property
    def reach_m(self) -> float:
        return math.inf

    def _physical(self, *, t, d, occ, names):
        return np.full(d.shape, OK, dtype=np.int8), None


@register_link_model("made_net")
class MadeNet(DiskLos):
    """MADE-Net's communication success probability on top of disk + line of sight.

    An exchange is tried on every evaluation where the link is physically up, not injected
    and not blocked. It fails with ``1 - success_prob``; the failed evaluation and the next
    ``dropout_steps`` evaluations are down with cause ``loss``. The block counts evaluations,
    whatever the geometry does meanwhile.
    """

    def __init__(self, config: CommConfig, *, seed: int = 0, symmetric: bool = True) -> None:
        super().__init__(config, seed=seed, symmetric=symmetric)
        self._blocked = _PairState(fill=0, dtype=np.int64)  # evaluations still blocked

    def _loss(self, *, cause, names):
        remaining = self._blocked.for_names(names)
        n = len(names)
        u = self._draw(n)
        # Blocked links stay down; the block runs down with every evaluation
        blocked = remaining > 0
        cause[blocked & (cause == OK)] = LOSS
        remaining[blocked] -= 1
        # Try an exchange on the remaining up links
        failed = (cause == OK) & (u >= self.config.made_net.success_prob)
        np.fill_diagonal(failed, False)
        cause[failed] = LOSS
        remaining[failed] = self.config.made_net.dropout_steps


@register_link_model("path_loss")
class PathLoss(LinkModel):
    """Log-distance path loss + obstacle attenuation + log-normal shadowing.

    ``PL(d) = ref_loss_db + 10 n log10(max(d, 1 m)) + obstacle_loss_db * occlusions + X``; the
    link is up when ``tx_power_dbm - PL >= rx_threshold_dbm``. ``range_m`` is not used: the
    budget sets the reach.

    Shadowing X is Gaussian with ``shadowing_std_db``, truncated at ±4σ so that
    :attr:`reach_m` is exact, and correlated in time per pair as an AR(1) process with time
    constant ``shadowing_tau_s`` (X_k = ρ X_{k-1} + sqrt(1-ρ²) σ ε, ρ = exp(-Δt/τ)); τ = 0
    redraws it at every evaluation. Because robots move slowly, time correlation stands in for
    the spatial correlation of real shadowing. A link down only because of X has cause
    ``loss``.
    """

    SHADOW_CLIP = 4.0

    def __init__(
        self,
        config: CommConfig,
        *,
        seed: int = 0,
        symmetric: bool = True,
        shadowing_tau_s: float = 1.0,
    ) -> None:
        super().__init__(config, seed=seed, symmetric=symmetric)
        self.shadowing_tau_s = shadowing_tau_s
        self._shadow = _PairState(fill=np.nan, dtype=np.float64)  # in units of σ
        self._last_t: float | None = None

    @property
    def reach_m(self) -> float:
        pl = self.config.path_loss
        budget = pl.tx_power_dbm - pl.rx_threshold_dbm - pl.ref_loss_db
        budget += self.SHADOW_CLIP * pl.shadowing_std_db
        return max(1.0, 10.0 ** (budget / (10.0 * pl.exponent)))

    def mean_loss_db(self, d: np.ndarray, occ: np.ndarray | int = 0) -> np.ndarray:
        """Path loss without shadowing."""
        pl = self.config.path_loss
        d = np.maximum(np.asarray(d, dtype=float), 1.0)
        return pl.ref_loss_db + 10.0 * pl.exponent * np.log10(d) + pl.obstacle_loss_db * occ

    def _physical(self, *, t, d, occ, names):
        pl = self.config.path_loss
        n = len(names)
        # Shadowing: AR(1) in time per pair, fresh pairs drawn from the stationary law
        shadow = self._shadow.for_names(names)
        rho = 0.0
        if self._last_t is not None and self.shadowing_tau_s > 0:
            rho = math.exp(-max(t - self._last_t, 0.0) / self.shadowing_tau_s)
        fresh = np.isnan(shadow)
        z = self._normal(n)
        shadow[:] = np.where(fresh, z, rho * shadow + math.sqrt(1.0 - rho**2) * z)
        shadow[:] = np.clip(shadow, -self.SHADOW_CLIP, self.SHADOW_CLIP)
        self._last_t = t
        # Link budget and the first cause that fails it
        free = pl.tx_power_dbm - self.mean_loss_db(d)
        blocked = free - pl.obstacle_loss_db * occ
        rssi = blocked - pl.shadowing_std_db * shadow
        cause = np.full(d.shape, OK, dtype=np.int8)
        down = rssi < pl.rx_threshold_dbm
        cause[down] = LOSS
        cause[down & (blocked < pl.rx_threshold_dbm)] = OCCLUSION
        cause[down & (free < pl.rx_threshold_dbm)] = RANGE
        return cause, rssi
