"""Test helpers shared by the DR tests: Gaussians inside the ambiguity sets, empirical CVaR.

``docs/maths.md`` ("How the bounds are checked") says how each DR claim is
checked: draw ``N(mu', Sigma')`` inside the set around a belief, sample the obstacle state
``(xi, v)``, and compare the empirical CVaR of the true ``G`` with the bound (or with 0 at
a filter's output). This module holds the sampling part, so the barrier, ambiguity and
filter tests draw the same distributions.

Imported as ``import dro_sampling`` (pytest's rootdir import mode puts ``tests/`` on
``sys.path``). Only library primitives of wbsafe are used (``gaussian_w2``,
``surrogate_set``); the bounds themselves are never evaluated here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import brentq

from wbsafe.ambiguity import gaussian_w2, surrogate_set, tau

__all__ = ["dir_members", "draw_in_ball", "empirical_cvar", "psd_sqrt", "set_members", "unit"]


def unit(x: np.ndarray) -> np.ndarray:
    """``x / ||x||`` (``x`` itself when it is zero)."""
    n = np.linalg.norm(x)
    return x / n if n > 0 else x


def psd_sqrt(a: np.ndarray) -> np.ndarray:
    """Symmetric square root of a PSD matrix (eigenvalues clipped at 0)."""
    w, v = np.linalg.eigh(a)
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def draw_in_ball(
    rng: np.random.Generator, mu: np.ndarray, S: np.ndarray, r: float, frac: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian ``N(mu', S')`` with ``W2 = frac * r`` around ``N(mu, S)`` (random direction).

    Direction: random mean shift ``m0`` and random (non-symmetric) factor perturbation
    ``D0``, ``mu' = mu + t m0``, ``S' = (S^1/2 + t D0)(S^1/2 + t D0)^T``; Bures <=
    ``||t D0||_F``, so at ``t0 = frac r / ||(m0, D0)||`` the distance is <= ``frac r``; a
    root search on ``t`` then puts it on the sphere ``W2 = frac r``, and a last shrink
    lands it inside, not just beside, the sphere.
    """
    m0 = rng.normal(size=mu.size)
    D0 = rng.normal(size=S.shape)
    root = psd_sqrt(S)
    target = frac * r

    def member(t: float) -> tuple[np.ndarray, np.ndarray]:
        B = root + t * D0
        return mu + t * m0, B @ B.T

    def w2(t: float) -> float:
        return gaussian_w2(mu, S, *member(t))

    lo = target / math.sqrt(np.sum(m0**2) + np.sum(D0**2))  # W2 <= target here
    hi = 2 * lo
    while w2(hi) < target:
        hi *= 2
    t = brentq(lambda s: w2(s) - target, lo, hi, xtol=1e-13 * lo, rtol=1e-12)
    while w2(t) > target:
        t *= 1 - 1e-10
    return member(t)


def set_members(
    c: dict[str, Any], mode: str, kappa: float, alpha: float, rng: np.random.Generator
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Gaussians (label, mean shift (6,), cov (6, 6)) inside the ambiguity set of ``mode``.

    ``mode="dir"`` is drcbf-dir's set, the W2 ball of radius ``kappa`` in the belief's
    whitened coordinates (:func:`dir_members`).

    ``c`` holds one pair and a command: ``p`` (3,), ``J`` (3, nv), ``mean`` (6,), ``cov``
    (6, 6), ``u`` (nv,).

    Worst-ish members put the full mean-shift radius along the vectors the bound
    multiplies (z = [a - mu_v + alpha delta; delta]) and push the covariance to its
    spectral bound in those directions; "coupled" correlates e = -w / alpha, which
    maximises the quadratic term -2 e^T w - alpha ||e||^2; "w2" is a random member on
    the boundary of the W2 ball itself.
    """
    if mode == "dir":
        return dir_members(c, kappa, alpha, rng)
    s = surrogate_set(c["cov"], kappa, mode)  # type: ignore[arg-type]
    delta = c["p"] - c["mean"][:3]
    mu_v = c["mean"][3:]
    z_xi = c["J"] @ c["u"] - mu_v + alpha * delta
    I3, I6 = np.eye(3), np.eye(6)
    coupled = np.block([[I3 / alpha**2, -I3 / alpha], [-I3 / alpha, I3]])
    out = []
    rho = rng.uniform(0, 1)
    if mode == "joint":
        r, lam, lo = s.r_xi, s.lam_xi, s.lam_xi_lo
        zh = unit(np.r_[z_xi, delta])
        out.append(("rank1", r * zh, lo * I6 + (lam - lo) * np.outer(zh, zh)))
        anti = np.block([[I3, -rho * I3], [-rho * I3, I3]]) / (1 + rho)
        out.append(("iso", r * zh, lo * I6 + (lam - lo) * anti))
        m = r / math.sqrt(1 + alpha**-2) * unit(delta - z_xi / alpha)
        out.append(("coupled", np.r_[-m / alpha, m], lo * I6 + (lam - lo) / (1 + alpha**-2) * coupled))
        mp, Sp = draw_in_ball(rng, c["mean"], c["cov"], r)
        out.append(("w2", mp - c["mean"], Sp))
    else:
        B0 = np.diag([s.lam_xi_lo] * 3 + [s.lam_v_lo] * 3)
        shift = np.r_[s.r_xi * unit(z_xi), s.r_v * unit(delta)]
        col = np.r_[math.sqrt(s.lam_xi - s.lam_xi_lo) * unit(z_xi), math.sqrt(s.lam_v - s.lam_v_lo) * unit(delta)]
        out.append(("rank1", shift, B0 + np.outer(col, col)))
        cr = -rho * math.sqrt(s.lam_xi * s.lam_v)
        out.append(("iso", shift, np.block([[s.lam_xi * I3, cr * I3], [cr * I3, s.lam_v * I3]])))
        sw2 = min(s.lam_v - s.lam_v_lo, alpha**2 * (s.lam_xi - s.lam_xi_lo))
        mw = min(s.r_v, alpha * s.r_xi) * unit(delta - z_xi / alpha)
        out.append(("coupled", np.r_[-mw / alpha, mw], B0 + sw2 * coupled))
        mu, cov = c["mean"], c["cov"]
        mx, Sx = draw_in_ball(rng, mu[:3], cov[:3, :3], s.r_xi)
        mv, Sv = draw_in_ball(rng, mu[3:], cov[3:, 3:], s.r_v)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        C = psd_sqrt(Sx) @ (rng.uniform(0, 1) * q) @ psd_sqrt(Sv)  # ||K|| <= 1: PSD joint
        out.append(("w2", np.r_[mx, mv] - mu, np.block([[Sx, C], [C.T, Sv]])))
    for label, dm, Sp in out:
        assert s.contains(dm, Sp, rtol=1e-7), (label, mode)
    return out


def dir_members(
    c: dict[str, Any], kappa: float, alpha: float, rng: np.random.Generator, eps: float = 0.05
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Members of drcbf-dir's set: ``N(mu + L m', L S' L^T)`` with ``W2(N(m', S'), N(0, I)) <=
    kappa`` (``L L^T = Sigma``). "gelbrich": the worst case of the linear part, mean shift
    ``rho1 a'`` and ``S'^1/2 = I + rho2 a' a'^T`` along ``a' = L^T z / ||L^T z||``
    (``rho1^2 + rho2^2 = kappa^2``, split as the worst case ``rho1 : rho2 = 1 : tau``);
    "velocity": the whole radius on a velocity error ``w`` with ``e = -w / alpha``, which
    drives the quadratic term;
    "w2": a random member on the whitened W2 sphere."""
    tau_ = tau(eps)
    cov = c["cov"]
    L = np.linalg.cholesky(cov)
    delta = c["p"] - c["mean"][:3]
    z = np.r_[c["J"] @ c["u"] - c["mean"][3:] + alpha * delta, delta]
    a = unit(L.T @ z)
    rho1, rho2 = kappa / math.sqrt(1 + tau_**2), kappa * tau_ / math.sqrt(1 + tau_**2)
    root = np.eye(6) + rho2 * np.outer(a, a)
    out = [("gelbrich", L @ (rho1 * a), L @ root @ root @ L.T)]
    v = unit(np.linalg.solve(L, np.r_[-delta / alpha, delta]))
    out.append(("velocity", L @ (kappa * v), cov.copy()))
    mp, Sp = draw_in_ball(rng, np.zeros(6), np.eye(6), kappa)
    out.append(("w2", L @ mp, L @ Sp @ L.T))
    for label, dm, Sm in out:  # inside the set, in whitened coordinates
        Li = np.linalg.inv(L)
        assert gaussian_w2(np.zeros(6), np.eye(6), Li @ dm, Li @ Sm @ Li.T) <= kappa * (1 + 1e-7), label
    return out


def empirical_cvar(g: np.ndarray, eps: float) -> tuple[float, float]:
    """Mean of the worst ceil(eps N) samples, and its standard error.

    The standard error comes from the CVaR estimator's influence function,
    se = std((G - VaR)_+) / (eps sqrt(N)).
    """
    k = math.ceil(eps * g.size)
    top = np.partition(g, g.size - k)[g.size - k :]
    var = float(np.min(top))
    se = float(np.std(np.maximum(g - var, 0.0))) / (eps * math.sqrt(g.size))
    return float(np.mean(top)), se
