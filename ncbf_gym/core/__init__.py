"""The compiled kernel: every formula of the ACC model, the barriers, the CLF and the QP.

Each formula is written once here, as a plain-float function compiled by numba
(``cache=True``), and every path of the package is built from it: the scalar path (one
state, through a compiled entry point), the batched path (a ``prange`` loop over N
states) and the rows that the numeric QP backends receive. This subpackage imports no
Gymnasium, no environment, no wrapper and no solver.

* :mod:`ncbf_gym.core.model` -- the constants (:class:`Model`), the resistance, the drift
  and one zero-order-hold period, solved exactly (:mod:`ncbf_gym.core.flow`);
* :mod:`ncbf_gym.core.barriers` -- one file per barrier (NCBF, HOCBF, headway, the braking
  guard), each a :class:`~ncbf_gym.core.barriers.Barrier`, and their registry;
* :mod:`ncbf_gym.core.clf` -- the CLF ``V = (v - vT)^2``;
* :mod:`ncbf_gym.core.qp` -- the rows of the scaled QP, its exact solution and fallback,
  one state and a batch.
"""

import os

import numba

if "NUMBA_THREADING_LAYER" not in os.environ:
    # numba's workqueue layer: its threads sleep between batches, where OpenMP's spin, which
    # on a 2-core machine slows the main thread and every other process (16,384 RK4
    # periods on 2 threads: 2.3 ms with workqueue, 11.9 ms with OpenMP beside a test run).
    # It takes one parallel batch at a time per process; set NUMBA_THREADING_LAYER to
    # choose another layer.
    numba.config.THREADING_LAYER = "workqueue"
