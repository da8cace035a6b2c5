"""The MuJoCo full-dynamics plant (see plant.py) and its parts.

- mjcf.py: model generation (MjSpec) and the committed models in ``models/``
  (``snake-mj models --write models/``)
- kernel.py: the compiled control period (all its physics steps in one call)
- capi.py: the MuJoCo C functions the compiled loop calls by address
- friction.py: the viscous ground friction law, applied as generalised forces
- actuation.py: computed torque (collocated PFL) and PD servos
- estimator.py: the reduced state from the full MuJoCo state

``MujocoPlant`` is imported on first use, so ``python -m snake_mj.plants.mujoco.mjcf`` runs
without importing the plant first.
"""

__all__ = ["MujocoPlant"]


def __getattr__(name: str):
    if name == "MujocoPlant":
        try:
            from snake_mj.plants.mujoco.plant import MujocoPlant
        except AttributeError as exc:  # would read as "no attribute MujocoPlant" otherwise
            raise ImportError(f"cannot import the MuJoCo plant: {exc!r}") from exc
        return MujocoPlant
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
