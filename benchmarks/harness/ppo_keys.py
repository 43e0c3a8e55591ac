"""Rewrite the shared SB3 harness's ``REEDRL_PPO_SET`` with reedrl's real PPO keys (in place).

    python benchmarks/harness/ppo_keys.py COPY/sb3_bench.py [KEY=VALUE ...]

Only the block's keys change; its values stay the harness's ``PPO`` settings, so both sides run
the same PPO. Extra ``KEY=VALUE`` pairs are appended (values as on the ``--set`` command line).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

# the harness's guess -> reedrl's key (`reedrl train walker-walk --algo ppo --print-config`)
KEYS = {
    "ppo.n_envs": "prefppo.num_envs",
    "ppo.lr": "ppo.learning_rate",
    "ppo.discount": "ppo.gamma",
}
# SB3's side wraps no VecNormalize: reedrl's running observation normalisation would be extra work
FIXED = {"prefppo.normalize_obs": "False"}


def rewrite(source: str, extra: list[str]) -> str:
    block = re.search(r"^REEDRL_PPO_SET = \{\n(.*?)^\}\n", source, re.S | re.M)
    if block is None:
        raise SystemExit("ppo_keys: no REEDRL_PPO_SET block in the harness (has it changed?)")
    lines = []
    for line in block.group(1).splitlines():
        key = re.match(r'\s*"([^"]+)":', line)
        if key and key.group(1) in KEYS:
            line = line.replace(f'"{key.group(1)}"', f'"{KEYS[key.group(1)]}"', 1)
        lines.append(line)
    for key, value in FIXED.items():
        lines.append(f'    "{key}": {value},')
    for pair in extra:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"ppo_keys: --reedrl-ppo-set wants KEY=VALUE, got {pair!r}")
        lines.append(f"    {key!r}: {value!r},")
    body = "\n".join(lines) + "\n"
    return source[: block.start(1)] + body + source[block.end(1):]


def main() -> None:
    path = Path(sys.argv[1])
    path.write_text(rewrite(path.read_text(), sys.argv[2:]))


if __name__ == "__main__":
    main()
