"""Controllers that misbehave on purpose, for tests/test_safe_output.py: each wraps the paper's
and breaks one rule at one time (RAISE_AT [s], or its first step)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from snake_mj.control.paper import PaperController

RAISE_AT = 0.5


class _Wrap:
    def __init__(self, scenario):
        self.inner = PaperController(scenario)

    def reset(self, state):
        self.inner.reset(state)

    def step(self, t, state):
        return self.inner.step(t, state)


class RaisesLater(_Wrap):
    def step(self, t, state):
        if t >= RAISE_AT:
            raise RuntimeError("the user's controller broke")
        return super().step(t, state)


class ReturnsNone(_Wrap):
    def step(self, t, state):
        return None


class OneRobotCommand(_Wrap):
    """A command for robot 1 only (of 3)."""

    def step(self, t, state):
        out = super().step(t, state)
        cmd = out.command
        return replace(out, command=replace(cmd, **{f: getattr(cmd, f)[:1] for f in (
            "phi_ref", "phi_dot_ref", "phi_ddot_ref", "phi_dddot_ref")}))


class BadSignalShape(_Wrap):
    def step(self, t, state):
        out = super().step(t, state)
        return replace(out, signals={**out.signals, "mine": np.zeros(7)})


class NanAtStart(_Wrap):
    def step(self, t, state):
        out = super().step(t, state)
        return replace(out, command=replace(out.command, phi_ref=out.command.phi_ref * np.nan))


class NanLater(_Wrap):
    def step(self, t, state):
        out = super().step(t, state)
        if t >= RAISE_AT:
            return replace(out, command=replace(out.command, phi_ref=out.command.phi_ref * np.nan))
        return out


class _InterruptingSignals(dict):
    """A signals dict whose iteration is interrupted half-way, as a Ctrl-C inside the
    recorder's appends would be."""

    def items(self):
        for i, item in enumerate(super().items()):
            if i == 3:
                raise KeyboardInterrupt
            yield item


class InterruptInsideRecorder(_Wrap):
    def step(self, t, state):
        out = super().step(t, state)
        if t >= RAISE_AT:
            return replace(out, signals=_InterruptingSignals(out.signals))
        return out


class SignalShapeChanges(_Wrap):
    """phi_o reported per robot, then per joint from RAISE_AT on."""

    def step(self, t, state):
        out = super().step(t, state)
        if t >= RAISE_AT:
            phi_o = np.repeat(out.signals["phi_o"][:, None], state.phi.shape[1], axis=1)
            return replace(out, signals={**out.signals, "phi_o": phi_o})
        return out


class KillsWorker(_Wrap):
    """Ends its process at RAISE_AT without a word (a segfault, the OOM killer), for the
    sweep's crashed-worker test."""

    def step(self, t, state):
        if t >= RAISE_AT:
            import os
            os._exit(3)
        return super().step(t, state)


class InterruptedInGeneratedCode(_Wrap):
    """Ctrl-C landing while the set-up runs code made by ``exec`` of a string (as dataclasses
    and numba do), caught by the CLI like any interrupt during start-up."""

    def __init__(self, scenario):
        super().__init__(scenario)
        exec("raise KeyboardInterrupt('SIGINT')")  # noqa: S102


class RaisesKeyboardInterrupt(_Wrap):
    """Raises KeyboardInterrupt at RAISE_AT, as code that traps a signal badly would: inside
    a sweep worker that is no result (an ``error`` row), not the user's interrupt."""

    def step(self, t, state):
        if t >= RAISE_AT:
            raise KeyboardInterrupt
        return super().step(t, state)
