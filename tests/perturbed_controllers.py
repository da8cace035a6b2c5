"""Deliberately broken variants of the paper's controller, for the regression-harness tests."""

from __future__ import annotations

from snake_mj.control.paper import PaperController


class WrongSignFormation(PaperController):
    """The formation law (51) with the printed (wrong) sign: v_t,ref = v_d + g(·).

    g(x) = (2a/π) atan(x) with the bound a negated is -g, and g' becomes -g'; the controller
    reads the law's parameters at every reset."""

    def __init__(self, scenario):
        super().__init__(scenario)
        self.formation.a = -self.formation.a
