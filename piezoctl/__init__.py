"""piezoctl: robust structured control design for uncertain piezoelectric microactuators.

Implements the method of "Robust Structured Controllers for Uncertain Piezoelectric
Microactuators" (shaping filter + nu-gap + HKA-tuned PID). Library first: every stage is a
function returning a result dataclass; the ``piezoctl`` command line is a thin layer over them.

Layers: :mod:`piezoctl.lti` (LTI mathematics), :mod:`piezoctl.stages` (design stages),
:mod:`piezoctl.io` (spec, files, pipeline, output); the names below are the public API.
"""

__version__ = "0.1.0"

_EXPORTS = {
    "DelayTF": "piezoctl.lti.system", "as_system": "piezoctl.lti.system",
    "Expression": "piezoctl.lti.expr",
    "Family": "piezoctl.lti.family", "Box": "piezoctl.lti.family",
    "nugap": "piezoctl.lti.nugap", "worst_case_nugap": "piezoctl.lti.worstcase", "chordal": "piezoctl.lti.nugap",
    "stability_margin": "piezoctl.lti.margins", "loop_stability": "piezoctl.lti.margins",
    "weighted_sensitivity_norm": "piezoctl.lti.margins",
    "spectral_abscissa_pade": "piezoctl.lti.margins",
    "hka": "piezoctl.stages.hka", "HKAResult": "piezoctl.stages.hka",
    "design_shaping_filter": "piezoctl.stages.shaping", "ShapingResult": "piezoctl.stages.shaping",
    "design_pid": "piezoctl.stages.pid", "evaluate_pid": "piezoctl.stages.pid", "pid_tf": "piezoctl.stages.pid",
    "PIDResult": "piezoctl.stages.pid",
    "design_hinf": "piezoctl.stages.hinf", "HinfResult": "piezoctl.stages.hinf",
    "verify_design": "piezoctl.stages.verify", "simulate_loops": "piezoctl.lti.loopsim",
    "step_figures": "piezoctl.lti.stepfigures", "loop_modes": "piezoctl.lti.modes",
    "design_pid_performance": "piezoctl.stages.pidperf", "PerformancePID": "piezoctl.stages.pidperf",
    "Requirements": "piezoctl.stages.timedesign", "worst_plant": "piezoctl.stages.timedesign",
    "identify": "piezoctl.stages.identify", "fit_experiment": "piezoctl.stages.identify",
    "Structure": "piezoctl.stages.identify", "load_experiment": "piezoctl.io.data",
    "load_spec": "piezoctl.io.spec", "build_problem": "piezoctl.io.problem",
    "run_design": "piezoctl.io.pipeline",
    "implement_controller": "piezoctl.lti.discretize", "discretize_block": "piezoctl.lti.discretize",
    "sample_plants": "piezoctl.lti.sampled", "simulate_sampled": "piezoctl.lti.sampled",
    "implement_designs": "piezoctl.stages.implement", "c_header": "piezoctl.stages.export",
    "fit_frf": "piezoctl.stages.frf", "load_frf": "piezoctl.stages.frf",
    "run_simulate": "piezoctl.io.pipeline", "run_implement": "piezoctl.io.pipeline",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):  # lazy: keeps `piezoctl --help` free of numpy/scipy/control imports
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'piezoctl' has no attribute {name!r}")
