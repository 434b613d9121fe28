import os

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")

# CI runs hypothesis derandomized (same examples every run; `.ci/run` selects the profile); a local
# run draws new random examples, and what they find is pinned as explicit @example cases.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
