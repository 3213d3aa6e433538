"""The long run of the issue-12 mutation campaign: ``python bench/fuzz_campaign.py [N] [SEED]``.

Default 20,000 mutants (the CI test runs 2,000 with seed 2026). Prints the campaign summary as
JSON: mutants, failures by kind (crashes, over-allocation, lost frames, invented samples, broken
blocks, counts that do not reconcile), what was checked, the worst peak over its bound, seconds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import fuzzing  # noqa: E402  (tests/fuzzing.py: the campaign lives with the tests that run it)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20_000
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 1966
    res = fuzzing.run_campaign(n, seed=seed)
    print(json.dumps(res.summary(), indent=1))
    sys.exit(1 if res.failures else 0)


if __name__ == "__main__":
    main()
