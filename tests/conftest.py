import os
import tempfile

import pytest

# the prototype cache (evocad.prototype_cache) of a test run lives in a fresh folder, not the user's
os.environ.setdefault("EVOCAD_CACHE_DIR", tempfile.mkdtemp(prefix="evocad-test-cache-"))
from hypothesis import HealthCheck, settings

settings.register_profile(
    "evocad",
    deadline=None,
    max_examples=int(os.environ.get("EVOCAD_HYPOTHESIS_EXAMPLES", "20")),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)
settings.load_profile("evocad")


@pytest.fixture(scope="session")
def profile():
    from evocad import load_profile

    return load_profile()
