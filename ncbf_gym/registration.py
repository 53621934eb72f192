"""The registered Gymnasium ids of ncbf-gym; ``import ncbf_gym`` calls :func:`register_envs`.

=================================== =========================================================
id                                  environment
=================================== =========================================================
``ncbf_gym/ACC-v0``                 :class:`~ncbf_gym.envs.acc.ACCEnv`, unfiltered (preset
                                    ``none``)
``ncbf_gym/ACC-NCBF-v0``            ``ACCEnv`` in a :class:`~ncbf_gym.wrappers.SafetyFilterWrapper`
                                    with the preset ``ncbf``: NCBF, soft below the
                                    sampled-data guard (the wrapper's default)
``ncbf_gym/ACC-NCBFPaper-v0``       the same with the preset ``ncbf_paper``: the paper's
                                    NCBF, no guard
``ncbf_gym/ACC-NCBFBraking-v0``     preset ``ncbf_braking``: NCBF + the continuous-time
                                    braking guard
``ncbf_gym/ACC-Guard-v0``           preset ``guard``: the sampled-data guard alone
``ncbf_gym/ACC-HOCBF-v0``           preset ``hocbf``: the HOCBF of Xiao & Belta, no guard
``ncbf_gym/ACC-Headway-v0``         preset ``headway``: the time-headway CBF, no guard
``ncbf_gym/ACCHighway-v0``          :class:`~ncbf_gym.envs.highway.ACCHighwayEnv`: the same
                                    problem in highway-env (needs the ``highway`` extra),
                                    unfiltered
``ncbf_gym/ACCHighway-NCBF-v0``     ``ACCHighwayEnv`` with the preset ``ncbf``, as
                                    ``ACC-NCBF-v0``
=================================== =========================================================

Each pre-filtered id is one preset (:data:`PRESET_IDS`; the presets are in
:mod:`ncbf_gym.filter.presets`) and means what ``--filter`` and the benchmark's
``filters`` mean by that name.

The ``ACCHighway`` ids import highway-env only when ``gym.make`` builds them; their
``gym.make`` keyword arguments are ``ACCHighwayEnv`` config keys (``v0``, ``z0``,
``lead``, ``params``, ``rear_vehicles_count``, ..., or ``config={...}``) and
``render_mode``, plus the wrapper's options for the pre-filtered one.

All have ``max_episode_steps = 300`` (the paper's 30 s at dt = 0.1 s). ``gym.make``
keyword arguments go to ``ACCEnv`` (``v0``, ``z0``, ``lead``, ``params``, ``render_mode``)
and, for the pre-filtered ids, also to the wrapper (``barrier``, ``guard``, ``clf``,
``solver``, ``log_path``, ``time_solver`` and the filter's gains); an explicit ``barrier``
or ``guard`` wins over the id's preset, as any ``gym.make`` keyword wins over the
registered ones (but then the id no longer names the filter: prefer the id of the
preset)::

    gym.make("ncbf_gym/ACC-NCBF-v0", lead="stop_and_go", lead_decel=9.81)

The ``unwrapped`` of a pre-filtered id is a :class:`~ncbf_gym.wrappers.FilteredEnv`, the
filter and ``ACCEnv`` as one env, so that ``check_env(env.unwrapped)`` checks the filtered
environment; ``unwrapped.acc_state``, ``params`` and ``lead`` are the ``ACCEnv``'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from ncbf_gym.envs.acc import ACCEnv
from ncbf_gym.envs.vector import ACCVectorEnv
from ncbf_gym.errors import check_keywords
from ncbf_gym.wrappers import (
    WRAPPER_OPTIONS,
    FilteredEnv,
    SafetyFilterWrapper,
    VectorSafetyFilterWrapper,
)

__all__ = [
    "ACC_ID",
    "ACC_NCBF_ID",
    "ACC_NCBF_PAPER_ID",
    "ACC_NCBF_BRAKING_ID",
    "ACC_GUARD_ID",
    "ACC_HOCBF_ID",
    "ACC_HEADWAY_ID",
    "ACC_HIGHWAY_ID",
    "ACC_HIGHWAY_NCBF_ID",
    "ENV_IDS",
    "MAX_EPISODE_STEPS",
    "PRESET_IDS",
    "VECTOR_ENTRY_POINTS",
    "make_filtered_acc",
    "make_filtered_acc_highway",
    "register_envs",
]

ACC_ID = "ncbf_gym/ACC-v0"
"""The unfiltered ACC env (:class:`~ncbf_gym.envs.acc.ACCEnv`)."""
ACC_NCBF_ID = "ncbf_gym/ACC-NCBF-v0"
"""``ACCEnv`` behind the default filter (preset ``ncbf``)."""
ACC_NCBF_PAPER_ID = "ncbf_gym/ACC-NCBFPaper-v0"
"""``ACCEnv`` behind the paper's NCBF as published (preset ``ncbf_paper``)."""
ACC_NCBF_BRAKING_ID = "ncbf_gym/ACC-NCBFBraking-v0"
"""``ACCEnv`` behind the NCBF and the braking guard (preset ``ncbf_braking``)."""
ACC_GUARD_ID = "ncbf_gym/ACC-Guard-v0"
"""``ACCEnv`` behind the sampled-data guard alone (preset ``guard``)."""
ACC_HOCBF_ID = "ncbf_gym/ACC-HOCBF-v0"
"""``ACCEnv`` behind the HOCBF (preset ``hocbf``)."""
ACC_HEADWAY_ID = "ncbf_gym/ACC-Headway-v0"
"""``ACCEnv`` behind the time-headway CBF (preset ``headway``)."""
ACC_HIGHWAY_ID = "ncbf_gym/ACCHighway-v0"
"""The highway-env variant, unfiltered (:class:`~ncbf_gym.envs.highway.ACCHighwayEnv`)."""
ACC_HIGHWAY_NCBF_ID = "ncbf_gym/ACCHighway-NCBF-v0"
"""The highway-env variant behind the default filter."""
MAX_EPISODE_STEPS = 300
"""Episode length of the registered ids: the paper's 30 s at dt = 0.1 s [steps]."""

PRESET_IDS: dict[str, str] = {
    "none": ACC_ID,
    "ncbf": ACC_NCBF_ID,
    "ncbf_paper": ACC_NCBF_PAPER_ID,
    "ncbf_braking": ACC_NCBF_BRAKING_ID,
    "guard": ACC_GUARD_ID,
    "hocbf": ACC_HOCBF_ID,
    "headway": ACC_HEADWAY_ID,
}
"""The ``ACCEnv`` id of every filter preset (:data:`ncbf_gym.filter.presets.FILTERS`):
``none`` is the unfiltered ``ACC-v0``, every other preset has its pre-filtered id."""

VECTOR_ENTRY_POINTS: dict[str, str | None] = {
    ACC_ID: "ncbf_gym.envs.vector:ACCVectorEnv",
    **{
        env_id: "ncbf_gym.registration:make_filtered_acc_vector"
        for env_id in PRESET_IDS.values()
        if env_id != ACC_ID
    },
    ACC_HIGHWAY_ID: None,  # highway-env steps one simulation per env: default vectorisation
    ACC_HIGHWAY_NCBF_ID: None,
}
"""Vector entry points, by id: ``gym.make_vec(id, num_envs=N, vectorization_mode=
"vector_entry_point")`` builds the batched ``ACCVectorEnv`` (and for the pre-filtered ids
the ``VectorSafetyFilterWrapper`` around it); ``None``: Gymnasium's default vectorisation."""

_SPECS: dict[str, dict[str, Any]] = {
    ACC_ID: {"entry_point": "ncbf_gym.envs.acc:ACCEnv", "kwargs": {}},
    **{
        env_id: {
            "entry_point": "ncbf_gym.registration:make_filtered_acc",
            "kwargs": {"preset": name},
        }
        for name, env_id in PRESET_IDS.items()
        if env_id != ACC_ID
    },
    # highway-env is imported lazily: the entry points are strings, resolved by gym.make.
    ACC_HIGHWAY_ID: {"entry_point": "ncbf_gym.envs.highway:ACCHighwayEnv", "kwargs": {}},
    ACC_HIGHWAY_NCBF_ID: {
        "entry_point": "ncbf_gym.registration:make_filtered_acc_highway",
        "kwargs": {"preset": "ncbf"},
    },
}

ENV_IDS = tuple(_SPECS)
"""Every id this module registers."""


ACC_ENV_KWARGS = ("v0", "z0", "lead", "params", "render_mode")
"""The ``gym.make`` keyword arguments of a pre-filtered id that go to ``ACCEnv``."""


def _split(
    kwargs: dict[str, Any], env_keys: Sequence[str], valid: Sequence[str], where: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``kwargs`` as ``(env's, wrapper's)``: the keys of ``env_keys`` and the rest.

    Raises:
        UnknownKeywordError: A key outside ``valid`` (a ``ConfigError`` and a ``TypeError``
            "unexpected keyword argument 'NAME'"), named with the valid ones.
    """
    check_keywords(where, kwargs, valid)
    env_kwargs = {k: v for k, v in kwargs.items() if k in env_keys}
    return env_kwargs, {k: v for k, v in kwargs.items() if k not in env_keys}


def make_filtered_acc(**kwargs: Any) -> gym.Env:
    """Entry point of the pre-filtered ids: ``FilteredEnv(SafetyFilterWrapper(ACCEnv(...)))``.

    ``gym.make`` puts its ``PassiveEnvChecker``, ``OrderEnforcing`` and ``TimeLimit``
    around the result, whose ``unwrapped`` is the :class:`~ncbf_gym.wrappers.FilteredEnv`;
    the wrapper's episode totals are running totals on every step, so the truncating step
    carries them although the ``TimeLimit`` is outside.

    Args:
        **kwargs: The keys of :data:`ACC_ENV_KWARGS` go to :class:`~ncbf_gym.envs.acc.ACCEnv`,
            the rest (``preset``, ``barrier``, ``guard``, ``clf``, ``solver``, ``log_path``,
            ``time_solver`` and the filter's gains) to
            :class:`~ncbf_gym.wrappers.SafetyFilterWrapper`, which names any unknown one.
    """

    valid = [*ACC_ENV_KWARGS, *WRAPPER_OPTIONS]
    env_kwargs, wrapper_kwargs = _split(kwargs, ACC_ENV_KWARGS, valid, "a pre-filtered ACC id")
    return FilteredEnv(SafetyFilterWrapper(ACCEnv(**env_kwargs), **wrapper_kwargs))


def make_filtered_acc_vector(
    num_envs: int = 1,
    max_episode_steps: int | None = MAX_EPISODE_STEPS,
    autoreset_mode: Any = "next_step",
    **kwargs: Any,
) -> gym.vector.VectorEnv:
    """Vector entry point of the pre-filtered ids: ``VectorSafetyFilterWrapper(ACCVectorEnv)``.

    Args:
        num_envs: Number of environments.
        max_episode_steps: Truncation of each episode [steps].
        autoreset_mode: ``"next_step"``, ``"same_step"`` or ``"disabled"``
            (``gym.make_vec(id, autoreset_mode=...)``).
        **kwargs: As for :func:`make_filtered_acc` (``log_path`` is not available here).
    """

    valid = [*ACC_ENV_KWARGS, *(k for k in WRAPPER_OPTIONS if k != "log_path")]
    env_kwargs, kwargs = _split(kwargs, ACC_ENV_KWARGS, valid, "a pre-filtered ACC vector env")
    venv = ACCVectorEnv(
        num_envs,
        max_episode_steps=max_episode_steps,
        autoreset_mode=autoreset_mode,
        **env_kwargs,
    )
    return VectorSafetyFilterWrapper(venv, **kwargs)


def make_filtered_acc_highway(**kwargs: Any) -> gym.Env:
    """Entry point of ``ncbf_gym/ACCHighway-NCBF-v0``: the filtered
    :class:`~ncbf_gym.envs.highway.ACCHighwayEnv` (highway-env imported here, lazily).

    ``FilteredEnv(SafetyFilterWrapper(ACCHighwayEnv(...), ...))``, as the pre-filtered ACC
    ids; registered with the preset ``ncbf`` (implicit NCBF row soft + sampled guard).

    Args:
        **kwargs: The wrapper's options (:data:`ncbf_gym.wrappers.WRAPPER_OPTIONS`:
            ``barrier``, ``guard``, ``clf``, ``solver``, ...) go to
            :class:`~ncbf_gym.wrappers.SafetyFilterWrapper`; ``config``, ``render_mode`` and
            config keys go to ``ACCHighwayEnv``.

    Raises:
        UnknownKeywordError: An unknown keyword (a ``ConfigError`` and a ``TypeError``; the
            message lists the valid ones).
    """
    from ncbf_gym.envs.highway import ACCHighwayEnv  # optional: highway-env

    env_keys = ("config", "render_mode", *ACCHighwayEnv.default_config())
    valid = [*WRAPPER_OPTIONS, "config", "render_mode", *sorted(env_keys[2:])]
    env_kwargs, wrapper_kwargs = _split(kwargs, env_keys, valid, "ncbf_gym/ACCHighway-NCBF-v0")
    return FilteredEnv(SafetyFilterWrapper(ACCHighwayEnv(**env_kwargs), **wrapper_kwargs))


make_filtered_acc.metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
make_filtered_acc_highway.metadata = make_filtered_acc.metadata


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium; ids already registered are left alone."""
    for env_id, spec in _SPECS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=spec["entry_point"],
            max_episode_steps=MAX_EPISODE_STEPS,
            vector_entry_point=VECTOR_ENTRY_POINTS[env_id],
            kwargs=dict(spec["kwargs"]),
        )
