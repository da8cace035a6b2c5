"""Deliberately broken variants of the paper's controller, for the regression-harness tests."""

from __future__ import annotations

from snake_mj.control.paper import PaperController


class WrongSignFormation(PaperController):
    """The formation law (51) with the printed (wrong) sign: v_t,ref = v_d + g(·)."""

    def __init__(self, scenario):
        super().__init__(scenario)
        law = self.formation
        g, g_prime = law.g, law.g_prime
        law.g = lambda x: -g(x)
        law.g_prime = lambda x: -g_prime(x)
