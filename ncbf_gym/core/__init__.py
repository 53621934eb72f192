"""The compiled kernel: every formula of the ACC model, the barriers, the CLF and the QP.

Each formula is written once here, as a plain-float function compiled by numba
(``cache=True``), and every path of the package is built from it: the scalar path (one
state, through a compiled entry point), the batched path (a ``prange`` loop over N
states) and the rows that the numeric QP backends receive. This subpackage imports no
Gymnasium, no environment, no wrapper and no solver.

* :mod:`ncbf_gym.core.model` -- the constants (:class:`Model`), the resistance, the drift,
  the acceleration and one zero-order-hold RK4 period;
* :mod:`ncbf_gym.core.barriers` -- one file per barrier (NCBF, HOCBF, headway, the braking
  guard), each a :class:`~ncbf_gym.core.barriers.Barrier`, and their registry;
* :mod:`ncbf_gym.core.clf` -- the CLF ``V = (v - vT)^2``;
* :mod:`ncbf_gym.core.qp` -- the rows of the scaled QP, its exact solution and fallback,
  one state and a batch.
"""
