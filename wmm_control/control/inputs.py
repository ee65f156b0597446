"""The NN input vector x_w (37): named tokens, each a block of signals, concatenated after a leading 1.

The paper's x_w after (37) is [1, x, e, ė, τ_ℓ, ė̂, μ, μ̇, μ̈] but its simulation uses N_i = 15; positions
(x, y) are unbounded (no compact set U) and φ jumps at ±π if wrapped, so we build x_w from tokens:

==============  =====  ====================================================
token           size   signal
==============  =====  ====================================================
``cos_phi``     1      cos φ (heading, continuous through ±π)
``sin_phi``     1      sin φ
``q_r``         n      arm joint angles [rad]
``gamma``       s      steering angles [rad]
``v``           p      pseudo-velocities v
``e``           p      output error e = y − y_d
``e_dot``       p      ė
``eps``         p      transformed error ε
``eps_dot``     p      ε̇
``mu``          p      envelope μ
``ppf_clock``   3      μ_1, μ̇_1, μ̈_1 (the envelope's shape in time; all outputs share it in the paper)
``y_d_ddot``    p      ÿ_d
==============  =====  ====================================================

The paper scenario uses [cos_phi, sin_phi, q_r, v, e, ppf_clock]: N_i = 2 + 2 + 4 + 4 + 3 = 15.
"""

from __future__ import annotations

import numpy as np

from wmm_control.errors import ConfigError

__all__ = ["TOKENS", "input_size", "InputBuilder"]

TOKENS = ("cos_phi", "sin_phi", "q_r", "gamma", "v", "e", "e_dot", "eps", "eps_dot", "mu", "ppf_clock", "y_d_ddot")


def _size(token: str, n: int, s: int, p: int) -> int:
    return {"cos_phi": 1, "sin_phi": 1, "q_r": n, "gamma": s, "ppf_clock": 3}.get(token, p)


def input_size(tokens: list[str], n: int, s: int, p: int) -> int:
    """N_i for a token list; ConfigError on an unknown token."""
    for t in tokens:
        if t not in TOKENS:
            raise ConfigError(f"nn.inputs: unknown token {t!r}; expected some of {', '.join(TOKENS)}")
    if not tokens:
        raise ConfigError("nn.inputs: at least one token is needed")
    return sum(_size(t, n, s, p) for t in tokens)


class InputBuilder:
    """Fills a preallocated x_w from the signals of one control step."""

    def __init__(self, tokens: list[str], n: int, s: int, p: int):
        self.tokens = list(tokens)
        self.N_i = input_size(self.tokens, n, s, p)
        self.n, self.s, self.p = n, s, p
        self._x = np.empty(self.N_i + 1)

    def build(self, q, v, e, e_dot, ppf, y_d_ddot) -> np.ndarray:
        """x_w = [1, tokens…] (a fresh copy)."""
        x = self._x
        x[0] = 1.0
        i = 1
        for t in self.tokens:
            if t == "cos_phi":
                x[i] = np.cos(q[2]); i += 1
            elif t == "sin_phi":
                x[i] = np.sin(q[2]); i += 1
            elif t == "ppf_clock":
                x[i:i + 3] = (ppf.mu[0], ppf.mu_dot[0], ppf.mu_ddot[0]); i += 3
            else:
                val = {"q_r": lambda: q[3 + self.s:], "gamma": lambda: q[3:3 + self.s], "v": lambda: v,
                       "e": lambda: e, "e_dot": lambda: e_dot, "eps": lambda: ppf.eps, "eps_dot": lambda: ppf.eps_dot,
                       "mu": lambda: ppf.mu, "y_d_ddot": lambda: y_d_ddot}[t]()
                x[i:i + val.size] = val; i += val.size
        return x.copy()
