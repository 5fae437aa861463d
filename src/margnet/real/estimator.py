"""The user-level estimator (``margnet.Estimator``): a trained model that estimates pose from a MARG record.

::

    est = margnet.Estimator.load("model.safetensors")     # a paper network or the default estimator
    out = est.estimate(margnet.read_log("flight.bbl"))    # EstimateRecord
    out.t_s, out.acc_mps2, out.vel_mps, out.pos_m            # s; m/s^2, m/s, m (world ENU)

:meth:`Estimator.estimate` is :func:`margnet.real.estimate.estimate_record`, the code path of
``margnet estimate`` after the log is read, so it gives the numbers the command writes.

Two model kinds, one front door: :class:`Estimator` is :class:`margnet.nn.Estimator` (a paper
network) plus :meth:`~Estimator.estimate`; a default-estimator file loads as
:class:`DefaultEstimator` (:class:`margnet.nn.hybrid.HybridEstimator` plus the same
``estimate``), registered as a virtual subclass, so ``isinstance(m, margnet.Estimator)`` holds
for both.
"""

from __future__ import annotations

from abc import ABCMeta
from pathlib import Path

from margnet.core.records import EstimateRecord, MargRecord
from margnet.nn.estimator import Estimator as NetworkEstimator
from margnet.nn.hybrid import HybridEstimator
from margnet.real.estimate import EstimateConfig, estimate_record


class _Estimates:
    """``estimate(record)`` for any model with a channel spec and ``predict`` (a mixin)."""

    def estimate(self, record: MargRecord, cfg: EstimateConfig | None = None, states=None) -> EstimateRecord:
        """Acceleration (the model's output), velocity and position of ``record``, world ENU.

        Parameters
        ----------
        record : MargRecord
            Body-frame readings, SI units (``margnet.read_log`` gives one from a file); the
            magnetometer (barometer) is needed only when the model's channels use it.
        cfg : EstimateConfig, optional
            Integration windows and rest detection (default: zero-velocity resets at rest).
        states : list of ``(t_s, p_m (3,), v_mps (3,))`` or a CSV path, optional
            Windows restart from these states (times from the record's first sample).

        Returns
        -------
        EstimateRecord
            ``t_s``, ``acc_mps2`` (gravity removed), ``vel_mps``, ``pos_m``, ``quat_wxyz``,
            ``window``, ``rest``, ``meta``; the channels are computed as the model's dataset
            computed them (rate change, filters at the NN rate, IMUf, Baro).

        Raises
        ------
        ModelFileError
            The model records no usable channel spec.
        DataError
            A record the channels cannot be computed from (too short, NaN, no magnetometer or
            barometer where the model needs one, irregular time).
        """
        return estimate_record(self, record, cfg, states)


class Estimator(_Estimates, NetworkEstimator, metaclass=ABCMeta):
    """:class:`margnet.nn.Estimator` (network, scaling, metadata; ``load``, ``save``, ``predict``) plus
    :meth:`estimate`: acceleration, velocity and position of a whole record.

    :meth:`load` and :meth:`from_model` give a :class:`DefaultEstimator` for the default estimator.
    """

    @classmethod
    def load(cls, path: str | Path) -> Estimator | DefaultEstimator:
        """Read a model file of either kind (ModelFileError on any mismatch)."""
        model = super().load(path)  # a network as cls, or a HybridEstimator
        return model if isinstance(model, cls) else cls.from_model(model)

    @classmethod
    def from_model(cls, model) -> Estimator | DefaultEstimator:
        """The same model as the front-door class (e.g. ``margnet.train(...).model``); weights are shared."""
        if isinstance(model, HybridEstimator):
            return DefaultEstimator.from_model(model)
        est = cls(model.net, model.in_scale, model.out_scale, model.spec, model.columns, model.meta)
        est.path = model.path
        return est


class DefaultEstimator(_Estimates, HybridEstimator):
    """:class:`margnet.nn.hybrid.HybridEstimator` (the default estimator) plus :meth:`estimate`."""

    @classmethod
    def from_model(cls, model: HybridEstimator) -> DefaultEstimator:
        """The same default estimator as this class; arrays are shared, not copied."""
        if isinstance(model, cls):
            return model
        est = cls(model.spec, model.rate_hz, model.plan, model.W, model.cfnn, model.gain, model.axes, model.bias,
                  model.baro, model.meta)
        est.path = model.path
        return est

    @classmethod
    def load(cls, path: str | Path) -> DefaultEstimator:
        return cls.from_model(HybridEstimator.load(path))


Estimator.register(DefaultEstimator)
