import os

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")

# CI replays a fixed set of examples (a landing must not hinge on luck);
# local runs explore new ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
