"""What a link does to the messages it carries: delay, loss, noise (``[network]``), one small class each.

The channel (:mod:`formationkit.network.channel`) asks its link rule which links are in force and its
effects what those links deliver.  Each effect is built for one run and holds that run's state (the
delay's history, the loss's Gilbert-Elliott states and held messages, the noise's current draw); where
an effect is idle at a step it hands the messages on untouched, so a channel without active effects
computes exactly what the perfect channel computes.
"""

from __future__ import annotations

import numpy as np

from .history import History, PiecewiseDelay

__all__ = ["OutputDelay", "PacketLoss", "OutputNoise", "is_lossy"]


class OutputDelay:
    """Agent i hears at ``t`` what j sent at ``t - tau(t)`` (``network.output_delay``), interpolated
    linearly between the committed step starts (:class:`~formationkit.network.history.History`).

    Parameters
    ----------
    delay : PiecewiseDelay
    horizon : float
        Longest delay of the run [s].
    dt : float
        Step [s].
    """

    def __init__(self, delay: PiecewiseDelay, horizon: float, dt: float) -> None:
        self.delay = delay
        self.horizon = horizon
        self.dt = dt
        self._histories: dict[str, History] = {}

    def __call__(self, t: float) -> float:
        """The delay in force at ``t`` [s]."""
        return self.delay(t)

    def heard(self, t: float, sent: dict[str, np.ndarray], commit: bool) -> dict[str, np.ndarray]:
        """What arrives at ``t`` (``sent`` itself while the delay is zero); ``commit`` at a step's start."""
        if commit:
            for name, m in sent.items():
                hist = self._histories.get(name)
                if hist is None:
                    hist = self._histories[name] = History(m.shape, self.horizon, self.dt)
                hist.commit(t, m)
        tau = self.delay(t)
        if tau <= 0:
            return sent
        return {name: self._histories[name].at(t - tau, t, m) for name, m in sent.items()}


class PacketLoss:
    """Per-link packet loss (``network.loss``): Bernoulli or Gilbert-Elliott; the receiver holds the last
    message it received on a link.

    Parameters
    ----------
    loss : scenario ``Loss`` table
        ``model``, its probabilities, and ``links`` (``all``, or ``leader``: only links from node 0).
    rng : numpy.random.Generator
    """

    def __init__(self, loss, rng: np.random.Generator) -> None:
        self.loss = loss
        self.links = loss.links
        self.rng = rng
        self.mask: np.ndarray | None = None  # (E,) True where the link delivers at this step
        self._bad: np.ndarray | None = None  # Gilbert-Elliott: links in the bad state
        self._held: dict[str, np.ndarray] = {}

    def draw(self, sources: np.ndarray) -> np.ndarray:
        """Which of the links in force (their ``sources (E,)``) deliver at this step; kept as :attr:`mask`."""
        loss = self.loss
        n_edges = sources.size
        lossy = np.ones(n_edges, dtype=bool) if loss.links == "all" else (sources == 0)
        if loss.model == "bernoulli":
            lost = self.rng.random(n_edges) < loss.probability
        else:
            if self._bad is None or self._bad.size != n_edges:
                self._bad = np.zeros(n_edges, dtype=bool)
            r = self.rng.random(n_edges)
            bad = self._bad
            bad = np.where(bad, r >= loss.p_bad_to_good, r < loss.p_good_to_bad)
            self._bad = bad
            p = np.where(bad, loss.loss_bad, loss.loss_good)
            lost = self.rng.random(n_edges) < p
        self.mask = ~(lost & lossy)
        return self.mask

    def carry(self, old_index: np.ndarray) -> None:
        """The topology switched: ``old_index (E_new,)`` is each new link's index before, or -1 for a new link.
        Persisting links keep their Gilbert-Elliott state and held message; a new link's is filled at its
        first reception."""
        ok = old_index >= 0
        if self._bad is not None:
            bad = np.zeros(old_index.size, dtype=bool)
            bad[ok] = self._bad[old_index[ok]]
            self._bad = bad
        for name, held in self._held.items():
            carried = np.full((held.shape[0], old_index.size), np.nan)
            carried[:, ok] = held[:, old_index[ok]]
            self._held[name] = carried

    def deliver(self, name: str, values: np.ndarray, commit: bool) -> np.ndarray:
        """``values (size, E)`` as the receivers hold them: this step's message where the link delivers,
        the last one received elsewhere; the held messages are updated at a step's start (``commit``)."""
        held = self._held.get(name)
        if held is None or held.shape[1] != values.shape[1]:
            held = values.copy()
        held = np.where(np.isnan(held), values, held)
        if commit:
            held[:, self.mask] = values[:, self.mask]
            self._held[name] = held
        return np.where(self.mask, values, held)


def is_lossy(loss) -> bool:
    """Whether a ``Loss`` table can lose anything."""
    if loss is None:
        return False
    if loss.model == "bernoulli":
        return loss.probability > 0
    return loss.loss_good > 0 or (loss.loss_bad > 0 and loss.p_good_to_bad > 0)


class OutputNoise:
    """Gaussian noise of standard deviation ``std`` on every measured output (``network.noise``), drawn once
    per step.

    Parameters
    ----------
    std : float
    rng : numpy.random.Generator
    """

    def __init__(self, std: float, rng: np.random.Generator) -> None:
        self.std = std
        self.rng = rng
        self.current: np.ndarray | None = None

    def draw(self, shape: tuple[int, ...]) -> np.ndarray:
        self.current = self.rng.normal(0.0, self.std, size=shape)
        return self.current
