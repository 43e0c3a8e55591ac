"""Settings of the human teacher and its labelling server (``--set human.KEY=VALUE``).

Pure dataclass: importing it needs none of the ``reedrl[human]`` extra, so every run's config
carries it (runs with a synthetic teacher ignore it).
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass

from reedrl.errors import ConfigError

HUMAN_TEACHER = "human"
"""``pebble.teacher`` of a run labelled by people (``reedrl train TASK --teacher human``)."""

MODES = ("wait", "async")
"""``wait``: a session blocks until its M queries are answered (or ``max_wait`` passes);
``async``: the queries are posted, training goes on with the current reward, and the answers
are picked up at the next session (rl-teacher's way)."""

CLIP_QUALITIES = ("fast", "full")
"""``human.clip_quality``: ``fast`` leaves out shadows and multisampling, ``full`` renders as the task does."""

_HOST = re.compile(r"^[A-Za-z0-9.:\-]{1,253}$")


@dataclass(frozen=True)
class HumanConfig:
    """How a person labels the run's queries in the browser (used with ``pebble.teacher=human``)."""

    mode: str = "wait"
    """``wait`` (default) or ``async``: see :data:`MODES`."""
    host: str = "127.0.0.1"
    """Address the labelling server binds. A non-loopback address needs a token (generated
    and printed once when ``token`` is empty)."""
    port: int = 8765
    """TCP port of the labelling server (0: a free one, printed)."""
    public_url: str = ""
    """The URL labellers open, printed with the token and allowed as Host (e.g. a proxy's
    ``https://study.example.org/``). Empty: this machine's name for a wildcard ``host``
    (``0.0.0.0``, which opens nowhere else), else ``host``."""
    token: str = ""
    """Access token of the page (``?token=`` once, then an HttpOnly cookie). Empty: none on
    loopback, a generated one on any other host (kept in ``RUN/human/token``, owner-only; a
    token given here is saved in ``config.json`` like every setting)."""
    max_wait: float = 0.0
    """``wait`` mode: seconds a session waits for its answers before it goes on with those
    it has (0: no limit). The missing ones stay posted and are picked up later."""
    progress_every: float = 30.0
    """Seconds between the "waiting for N labels at URL (k/M)" log lines."""
    lease_s: float = 120.0
    """Seconds a query stays leased to the labeller it was shown to (renewed while shown)."""
    redundancy: int = 1
    """Labellers asked per query (k); with k > 1 the label is the mean of their non-skip
    answers and the page's statistics show their agreement."""
    clip_size: int = 256
    """Height and width of each segment's video, pixels."""
    fps: float = 25.0
    """Frame rate the clips play at (shown on the page with the slow-down against real time)."""
    render_workers: int = 0
    """Processes that render clips ahead of the labellers (0: the idle cores; in ``wait`` mode
    the trainer is idle while a session waits, in ``async`` mode it keeps ``threads`` cores)."""
    clip_quality: str = "fast"
    """``fast`` (default): clips without shadows and multisampling, 2.4x faster to render on a
    CPU (walker, 256 px, llvmpipe: 9.5 vs 23 ms a frame, measured), so a labeller never waits for
    them; ``full``: the task's own rendering (as pixel observations are rendered)."""
    instruction: str = ""
    """Text shown above the clips (empty: a default naming the task)."""
    gold_per_session: int = 0
    """Gold queries per session (0 = off, the default): pairs whose true returns differ clearly,
    drawn from the replay buffer and mixed in among every session's queries, so a labeller sees
    them as ordinary queries; their answers are never used for training (nor logged) and
    measure each labeller's accuracy against the true return (``reedrl label RUN --stats``).
    With ``pebble.teacher=human`` (a recorded synthetic run posts none). Our own quality
    control, with no paper source."""
    record: bool = False
    """With a synthetic teacher: keep every session's queries, with their segments' simulator
    states, in the labelling store (``RUN/human/labels.sqlite``) so that people can relabel the
    run's queries later, during or after training, with ``reedrl label RUN`` (their answers
    never reach the trainer). Costs one simulator state per buffered step (walker: 18
    float64). Off by default: B-Pref stores nothing of the kind. Implied by
    ``pebble.teacher=human``."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"human.mode {self.mode!r}; valid choices: {', '.join(MODES)}")
        if not isinstance(self.host, str) or not _HOST.match(self.host):
            raise ConfigError(f"human.host must be a host name or IP address, got {self.host!r}")
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            raise ConfigError(f"human.port must be an integer in [0, 65535], got {self.port!r}")
        if self.public_url and not re.fullmatch(r"https?://[A-Za-z0-9.\-\[\]:]+(/[A-Za-z0-9._~/\-]*)?", self.public_url):
            raise ConfigError(f"human.public_url must be an http:// or https:// URL with a host, got {self.public_url!r}")
        if self.token and not re.fullmatch(r"[A-Za-z0-9_\-]{16,128}", self.token):
            raise ConfigError("human.token must be 16-128 characters of [A-Za-z0-9_-]")
        for name in ("max_wait", "progress_every", "lease_s", "fps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0 or (name != "max_wait" and value == 0):
                raise ConfigError(f"human.{name} must be a positive number, got {value!r}")
        if isinstance(self.redundancy, bool) or not isinstance(self.redundancy, int) or not 1 <= self.redundancy <= 10:
            raise ConfigError(f"human.redundancy must be an integer in [1, 10], got {self.redundancy!r}")
        if isinstance(self.clip_size, bool) or not isinstance(self.clip_size, int) or not 16 <= self.clip_size <= 1024:
            raise ConfigError(f"human.clip_size must be an integer in [16, 1024], got {self.clip_size!r}")
        if isinstance(self.render_workers, bool) or not isinstance(self.render_workers, int) or not 0 <= self.render_workers <= 64:
            raise ConfigError(f"human.render_workers must be an integer in [0, 64], got {self.render_workers!r}")
        if self.clip_quality not in CLIP_QUALITIES:
            raise ConfigError(f"human.clip_quality {self.clip_quality!r}; valid choices: {', '.join(CLIP_QUALITIES)}")
        if isinstance(self.gold_per_session, bool) or not isinstance(self.gold_per_session, int) or not 0 <= self.gold_per_session <= 20:
            raise ConfigError(f"human.gold_per_session must be an integer in [0, 20], got {self.gold_per_session!r}")
        if not isinstance(self.record, bool):
            raise ConfigError(f"human.record must be true or false, got {self.record!r}")
        if len(self.instruction) > 500:
            raise ConfigError("human.instruction must be at most 500 characters")


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
