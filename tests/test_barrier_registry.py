"""Adding a barrier is one file: a barrier registered outside the package (the worked
example of docs/design.md, "How to add a barrier") works in the filter and the wrappers,
and its certified inputs equal a brute-force minimisation over the input interval."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numba import njit

from ncbf_gym import ACCEnv, ACCParams, ConfigError, SafetyFilter, SafetyFilterWrapper
from ncbf_gym import barriers as public
from ncbf_gym.core.barriers import BARRIERS, Barrier, register
from ncbf_gym.core.model import drift

P = ACCParams()


@njit(cache=True)
def _time_gap_lie(v, z, v_lead, m, k):
    t_gap = k[0]
    fv, fz = drift(v, v_lead, m)
    return z - m.a0 - t_gap * v, -t_gap * fv + fz, -t_gap / m.M


if "time_gap" not in BARRIERS:
    register(
        Barrier(
            name="time_gap",
            lie=_time_gap_lie,
            options={"time_gap": 1.0, "gain": 1.0},
            pack=lambda params, opts: (opts["time_gap"],),
            gain=lambda params, opts: opts["gain"],
            doc="constant time-gap barrier z - a0 - T v (test)",
        )
    )


def _h(v, z, t_gap):
    return z - P.a0 - t_gap * v


def test_lie_derivatives_against_autograd():
    rng = np.random.default_rng(0)
    v, z, vl = rng.uniform(0, 40, 500), rng.uniform(0, 150, 500), rng.uniform(0, 30, 500)
    lie = public.lie("time_gap", v, z, vl, P, {"time_gap": 1.5})
    tv = torch.tensor(v, requires_grad=True)
    tz = torch.tensor(z, requires_grad=True)
    h = _h(tv, tz, 1.5)
    h.sum().backward()
    fr = P.r0 * np.sign(v) + P.r1 * v + P.r2 * v * v  # resistance, written out here
    lf = tv.grad.numpy() * (-fr / P.M) + tz.grad.numpy() * (vl - v)
    lg = tv.grad.numpy() / P.M
    np.testing.assert_allclose(lie.h, h.detach().numpy(), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(lie.Lf, lf, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lie.Lg, lg, rtol=1e-12, atol=1e-15)


def _brute_force(v, z, vl, u_ref, t_gap, gain):
    """The QP without CLF by a grid over the input interval: the feasible accelerations
    (input, speed and time-gap rows, each written out here) nearest to ``u_ref / M``."""
    a = np.linspace(-P.cd * P.g, P.ca * P.g, 400_001)  # [m/s^2], step 2e-5
    fr = P.r0 * np.sign(v) + P.r1 * v + P.r2 * v * v
    ok = (a >= fr / P.M - (v - P.vmin)) & (a <= fr / P.M + (P.vmax - v))
    h = z - P.a0 - t_gap * v
    hdot = -t_gap * (a - fr / P.M) + (vl - v)  # dh/dt at acceleration a
    ok &= hdot + gain * h >= 0
    if not ok.any():
        return None
    feas = a[ok]
    return feas[np.argmin((feas - u_ref / P.M) ** 2)] * P.M


def test_certify_equals_brute_force():
    flt = SafetyFilter("time_gap", guard=None, barrier_options={"time_gap": 1.5, "gain": 0.8})
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(60):
        v, z, vl = rng.uniform(0, 30), rng.uniform(5, 120), rng.uniform(0, 30)
        u_ref = rng.uniform(P.u_min, P.u_max)
        want = _brute_force(v, z, vl, u_ref, 1.5, 0.8)
        res = flt.certify(v, z, vl, u_ref)
        assert res.feasible == (want is not None)
        if want is not None:
            checked += 1
            assert abs(res.u - want) <= 2e-5 * P.M  # the grid's step [N]
    assert checked > 20


def test_wrapper_takes_the_registered_barrier_and_bad_options_are_named():
    env = SafetyFilterWrapper(ACCEnv(), barrier="time_gap", guard=None)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0], np.float32))
    assert np.isfinite(info["safety/u_safe"])
    with pytest.raises(ConfigError, match="time_gap has no option 'T'"):
        SafetyFilter("time_gap", barrier_options={"T": 1.0})
    with pytest.raises(ConfigError, match=r"time_gap option time_gap=-1.0 is invalid"):
        SafetyFilter("time_gap", barrier_options={"time_gap": -1.0})
