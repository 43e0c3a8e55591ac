# The REED tests use tiny tensors too: share the rewards tests' single-thread fixture (autouse).
from tests.rewards.conftest import _single_thread  # noqa: F401
