"""piezoctl: robust structured control design for uncertain piezoelectric microactuators.

Implements the method of "Robust Structured Controllers for Uncertain Piezoelectric
Microactuators" (shaping filter + nu-gap + HKA-tuned PID). Library first: every stage is a
function returning a result dataclass; the ``piezoctl`` command line is a thin layer over them.
"""

__version__ = "0.1.0"

_EXPORTS = {
    "DelayTF": "piezoctl.system", "as_system": "piezoctl.system",
    "Expression": "piezoctl.expr",
    "Family": "piezoctl.family", "Box": "piezoctl.family",
    "nugap": "piezoctl.nugap", "worst_case_nugap": "piezoctl.worstcase", "chordal": "piezoctl.nugap",
    "stability_margin": "piezoctl.margins", "loop_stability": "piezoctl.margins",
    "weighted_sensitivity_norm": "piezoctl.margins",
    "spectral_abscissa_pade": "piezoctl.margins",
    "hka": "piezoctl.hka", "HKAResult": "piezoctl.hka",
    "design_shaping_filter": "piezoctl.shaping", "ShapingResult": "piezoctl.shaping",
    "design_pid": "piezoctl.pid", "evaluate_pid": "piezoctl.pid", "pid_tf": "piezoctl.pid",
    "PIDResult": "piezoctl.pid",
    "design_hinf": "piezoctl.hinf", "HinfResult": "piezoctl.hinf",
    "verify_design": "piezoctl.verify", "simulate_loops": "piezoctl.loopsim",
    "step_figures": "piezoctl.stepfigures", "loop_modes": "piezoctl.modes",
    "design_pid_performance": "piezoctl.pidperf", "PerformancePID": "piezoctl.pidperf",
    "Requirements": "piezoctl.timedesign", "worst_plant": "piezoctl.timedesign",
    "identify": "piezoctl.identify", "fit_experiment": "piezoctl.identify",
    "Structure": "piezoctl.identify", "load_experiment": "piezoctl.data",
    "load_spec": "piezoctl.spec", "build_problem": "piezoctl.problem",
    "run_design": "piezoctl.pipeline",
    "implement_controller": "piezoctl.discretize", "discretize_block": "piezoctl.discretize",
    "sample_plants": "piezoctl.sampled", "simulate_sampled": "piezoctl.sampled",
    "implement_designs": "piezoctl.implement", "c_header": "piezoctl.export",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):  # lazy: keeps `piezoctl --help` free of numpy/scipy/control imports
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'piezoctl' has no attribute {name!r}")
