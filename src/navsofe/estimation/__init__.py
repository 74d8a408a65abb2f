"""The estimation engine: evaluate a Kalman filter design against a truth model.

The engine runs the system protocol of :mod:`navsofe.estimation.system` (models implement it)
and knows nothing of INS or GPS. Public names (imported on first use, so that importing a
protocol class does not load the compiled kernels):

* the protocol: :class:`State`, :class:`StateSpace`, :class:`Dynamics`, :class:`Measurement`,
  :class:`Schedule`, :class:`System`, :class:`StateMap` (a time-varying filter-to-truth map);
* the problem: :class:`Problem`, :class:`FilterDesign` (its ``path``: :data:`FILTER_PATHS`),
  :class:`InitialCondition`, :class:`Prepared`;
* covariance analysis: :func:`run_covariance`, :class:`CovarianceResult`,
  :class:`NonPositiveInnovationWarning`, :func:`choose_path`;
* Monte Carlo: :func:`run_block` (one block of runs), :func:`combine_blocks`,
  :func:`run_streams`, :class:`BlockResult`, :class:`MonteCarloResult`;
* filter operations: :func:`ud_factor`, :func:`ud_to_cov`, :func:`ud_update`,
  :func:`ud_update_inplace`, :func:`ud_propagate`, :func:`joseph_update`, :func:`decorrelate`;
* discretisation: :class:`Structure`, :class:`Transition`, :class:`Discretizer`,
  :func:`van_loan` (and :func:`navsofe.estimation.discretize.discretize`, not exported here
  because it shares its module's name);
* recorded data: :class:`SequentialFilter`, :func:`rts_smooth`.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "system": ("State", "StateSpace", "Dynamics", "Measurement", "Schedule", "System", "StateMap"),
    "problem": ("Problem", "FilterDesign", "InitialCondition", "Prepared", "FILTER_PATHS"),
    "covariance": ("run_covariance", "CovarianceResult", "NonPositiveInnovationWarning", "choose_path"),
    "montecarlo": ("run_block", "combine_blocks", "run_streams", "BlockResult", "MonteCarloResult"),
    "ud": ("ud_factor", "ud_to_cov", "ud_update", "ud_update_inplace", "ud_propagate", "joseph_update"),
    "whitening": ("decorrelate",),
    "discretize": ("Structure", "Transition", "Discretizer", "van_loan"),
    "sequential": ("SequentialFilter", "rts_smooth"),
})
