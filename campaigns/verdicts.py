"""Analysis verdicts of a run's controller design, placed beside the measured metrics.

* 2-DOF (paper 1): the largest real part of the eigenvalues of Xi (24) for the outer controller
  actually realised (`controller.analysis.stability.xi_eigenvalues`), at the run's target attitude
  ``phi2*`` (``D_c0 = omega^2(phi2*) I``), and the damping ratio of the least-damped closed-loop
  pole pair of the linearised loop (52) with the inner-loop lag (``design_damping_ratio``, to set
  beside the measured ``damping_ratio``). ``hpf`` and ``motor-only`` have no ``C'(s)``: NaN.
* 1-DOF (paper 2): the quadratic-stability verdict of the switching free/contact system for the
  box ``[0, K] x [0, v]`` of the run's environment (Theorem 2 on a grid,
  `controller.analysis.switching.quadratic_stability_region`), the closed-loop stability of the
  contact model itself, and Theorem 1 over Table 3's impedances.

The verdicts use the controller's own robot model (including ``law.*`` overrides), never the
plant's: a table can therefore show where theory and simulation disagree. Verdicts are cached
per design within a worker process.
"""

from __future__ import annotations

import functools
import logging
import math
from typing import Any

from campaigns.parameters import RunSetup

logger = logging.getLogger(__name__)


def _hashable(value: Any) -> Any:
    """Lists (a ``law.realisation_band = [lo, hi]``) as tuples, so that the verdicts can be cached."""
    if isinstance(value, (list, tuple)):
        return tuple(_hashable(v) for v in value)
    return value


def law_key(law: Any) -> tuple:
    """A hashable, sorted form of a run's ``law.*`` overrides (a dict or ``(name, value)`` pairs)."""
    items = law.items() if isinstance(law, dict) else law
    return tuple(sorted((k, _hashable(v)) for k, v in items))


def design_verdicts(setup: RunSetup, env: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """Verdict columns for ``setup`` (``env`` = the 1-DOF environment (K, v) of the run)."""
    law = law_key(setup.law)
    if setup.robot == "2dof":
        phi2 = float(setup.trajectory.get("target2", math.pi / 8))
        return dict(_xi_verdict(setup.controller, law, setup.Ts, phi2))
    return dict(_quadratic_verdict(setup.controller, law, float(env[0]), float(env[1])))


def outer_design(name: str, law: Any, phi20: float) -> Any:
    """The paper-1 outer design of a law as deployed at ``phi20`` (`controller.registry.outer_design`).

    Uses the registry's defaults and the run's ``law.*`` overrides, exactly as `make_law` does
    (``hpf`` and ``motor-only`` have no ``C'(s)``: None). ``law``: ``(name, value)`` pairs or a dict.
    """
    return _outer_design(name, law_key(law), float(phi20))


@functools.lru_cache(maxsize=64)
def _outer_design(name: str, law: tuple, phi20: float) -> Any:
    from controller import registry  # noqa: PLC0415

    return registry.outer_design(name, phi20, **dict(law))


@functools.lru_cache(maxsize=256)
def _xi_verdict(name: str, law: tuple, Ts: float, phi20: float) -> tuple:
    from controller.analysis.stability import dominant_damping_ratio, xi_eigenvalues  # noqa: PLC0415

    from controller.registry import VARIANTS  # noqa: PLC0415

    if VARIANTS.get(name, (name,))[0] in ("hpf", "motor-only"):
        return (("xi_max_real", math.nan), ("xi_stable", None), ("design_damping_ratio", math.nan),
                ("verdict_note", f"{name}: no C'(s), no Xi (24)"))
    try:
        design = outer_design(name, law, phi20)
        check = xi_eigenvalues(design.c_prime, design.w2)
        zeta = dominant_damping_ratio(design.c_prime, design.w2, design.eps)
    except Exception as exc:  # noqa: BLE001 (a verdict must never stop a campaign)
        logger.warning("Xi verdict of %s failed: %s", name, exc)
        return (("xi_max_real", math.nan), ("xi_stable", None), ("design_damping_ratio", math.nan),
                ("verdict_note", f"Xi failed: {exc}"))
    return (("xi_max_real", float(check.max_real_part)), ("xi_stable", bool(check.stable)),
            ("design_damping_ratio", zeta), ("verdict_note", "; ".join(check.notes)))


def force_design(name: str, law: Any) -> tuple[Any, Any, float]:
    """``(design, OneDofRobot, eps)`` of a paper-2 law (registry defaults + ``law.*`` overrides)."""
    return _force_design(name, law_key(law))


@functools.lru_cache(maxsize=32)
def _force_design(name: str, law: tuple) -> tuple[Any, Any, float]:
    from controller import registry  # noqa: PLC0415
    from controller.design.force import OneDofRobot, design_dalpha, design_pd_equivalent
    from controller.laws.robots import Robot1Dof

    prm = registry.default_parameters("1dof")
    over = dict(law)
    prm.update({k: v for k, v in over.items() if k in prm})
    r = Robot1Dof(**{k: v for k, v in over.items() if k in set(Robot1Dof.field_names())})
    model = OneDofRobot(l=r.l, m=r.m, c=r.c, v0_over_m=r.v0 / r.m)
    eps = -1.0 / float(prm["p"])
    if name == "dalpha":
        d = design_dalpha(w_c0=30.0 if prm["w_c0"] is None else float(prm["w_c0"]),
                          phi_m_deg=float(prm["phi_m_deg"]), mu=float(prm["mu"]), eps=eps, robot=model,
                          alpha_decimals=prm["alpha_decimals"])
    else:
        d = design_pd_equivalent(w_c0=20.0 if prm["w_c0"] is None else float(prm["w_c0"]),
                                 phi_m_deg=float(prm["phi_m_deg"]), mu=float(prm["mu"]), eps=eps, robot=model)
    return d, model, eps


@functools.lru_cache(maxsize=32)
def _region(name: str, law: tuple, K_max: float, v_max: float) -> Any:
    from controller.analysis.switching import quadratic_stability_region  # noqa: PLC0415

    d, model, eps = force_design(name, law)
    return quadratic_stability_region(d.c_prime_ideal, model, eps, K_max=K_max, v_max=v_max, n_K=21, n_v=11,
                                      n_w=1500)


@functools.lru_cache(maxsize=1024)
def _quadratic_verdict(name: str, law: tuple, K: float, v: float) -> tuple:
    from controller.analysis.switching import closed_loop_stable, table3_check  # noqa: PLC0415

    try:
        d, model, eps = force_design(name, law)
        ctrl = d.c_prime_ideal
        contact_stable = bool(closed_loop_stable(ctrl, model, eps, K, v))
        K_max = max(20.0, 2.0 ** math.ceil(math.log2(max(K, 1e-9) * 1.05)))
        v_max = max(0.5, 2.0 ** math.ceil(math.log2(max(v, 1e-9) * 1.05)))
        box = bool(_region(name, law, K_max, v_max).contains(K, v))
        t3 = bool(table3_check(ctrl, model, eps)["passes"])
    except Exception as exc:  # noqa: BLE001
        logger.warning("quadratic-stability verdict of %s failed: %s", name, exc)
        return (("quad_stable", None), ("contact_model_stable", None), ("table3_theorem1", None),
                ("verdict_note", f"verdict failed: {exc}"))
    return (("quad_stable", box), ("contact_model_stable", contact_stable), ("table3_theorem1", t3),
            ("verdict_note", ""))
