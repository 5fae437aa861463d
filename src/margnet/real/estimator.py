"""The user-level estimator (``margnet.Estimator``): a trained model that estimates pose from a MARG record.

::

    est = margnet.Estimator.load("model.safetensors")
    out = est.estimate(margnet.read_log("flight.bbl"))    # EstimateRecord
    out.t_s, out.acc_mps2, out.vel_mps, out.pos_m            # s; m/s^2, m/s, m (world ENU)

:meth:`Estimator.estimate` is :func:`margnet.real.estimate.estimate_record`, the code path of
``margnet estimate`` after the log is read, so it gives the numbers the command writes.
"""

from __future__ import annotations

from margnet.core.records import EstimateRecord, MargRecord
from margnet.nn.estimator import Estimator as NetworkEstimator
from margnet.real.estimate import EstimateConfig, estimate_record


class Estimator(NetworkEstimator):
    """:class:`margnet.nn.Estimator` (network, scaling, metadata; ``load``, ``save``, ``predict``) plus
    :meth:`estimate`: acceleration, velocity and position of a whole record."""

    @classmethod
    def from_model(cls, model: NetworkEstimator) -> Estimator:
        """The same model as this class (e.g. ``margnet.train(...).model``); weights are shared, not copied."""
        est = cls(model.net, model.in_scale, model.out_scale, model.spec, model.columns, model.meta)
        est.path = model.path
        return est

    def estimate(self, record: MargRecord, cfg: EstimateConfig | None = None, states=None) -> EstimateRecord:
        """Acceleration (the network's output), velocity and position of ``record``, world ENU.

        Parameters
        ----------
        record : MargRecord
            Body-frame readings, SI units (``margnet.read_log`` gives one from a file); the
            magnetometer is needed only when the model's channels use it.
        cfg : EstimateConfig, optional
            Integration windows and rest detection (default: zero-velocity resets at rest).
        states : list of ``(t_s, p_m (3,), v_mps (3,))`` or a CSV path, optional
            Windows restart from these states (times from the record's first sample).

        Returns
        -------
        EstimateRecord
            ``t_s``, ``acc_mps2`` (gravity removed), ``vel_mps``, ``pos_m``, ``quat_wxyz``,
            ``window``, ``rest``, ``meta``; the channels are computed as the model's dataset
            computed them (rate change, filters at the NN rate, IMUf).

        Raises
        ------
        ModelFileError
            The model records no usable channel spec.
        DataError
            A record the channels cannot be computed from (too short, NaN, no magnetometer
            where the model needs one, irregular time).
        """
        return estimate_record(self, record, cfg, states)
