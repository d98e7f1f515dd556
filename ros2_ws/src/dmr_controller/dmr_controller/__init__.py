"""Reference trajectories, the SMC + robust saturation controller, baseline controllers, and the
trajectory_planner and controller nodes."""

from .baselines import LyapunovConfig, LyapunovController, PIDConfig, PIDController
from .smc import PRESETS, SlidingModeController, SMCConfig

CONTROLLERS = ("robust", "smc", "paper", "paper_smc", "pid", "pd", "lyapunov")


def default_config(name: str):
    """The config a controller of this name starts from (SMCConfig preset, PIDConfig, LyapunovConfig)."""
    if name in PRESETS:
        return PRESETS[name]
    if name in ("pid", "pd"):
        return PIDConfig()
    if name == "lyapunov":
        return LyapunovConfig()
    raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")


def make_controller(name: str, model, origin=(-1.0, 0.0), overrides: dict | None = None):
    """Build a controller by name; `overrides` changes fields of its config (errors name the key)."""
    overrides = dict(overrides or {})
    base = default_config(name)
    cls = SlidingModeController if name in PRESETS else PIDController if name in ("pid", "pd") else LyapunovController
    known = set(base.to_dict())
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown controller key(s) for {name}: {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    config = type(base)(**{**base.to_dict(), **overrides})
    if cls is SlidingModeController:
        return SlidingModeController(model, origin, config, name=name)
    if cls is PIDController:
        return PIDController(model, origin, config, derivative_only=name == "pd")
    return LyapunovController(model, origin, config)


__all__ = ["CONTROLLERS", "default_config", "make_controller", "SMCConfig", "PIDConfig", "LyapunovConfig"]
