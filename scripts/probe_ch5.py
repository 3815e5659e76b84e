"""One chapter-5 DS training-loop measurement (imjax.bench.ch5.training_loop), for A/B runs of XLA flags in
separate processes. Usage: [XLA_FLAGS=...] python scripts/probe_ch5.py BATCH TRIALS MAX_STEPS"""

import json
import os
import sys

from imjax.bench import ch5

r = ch5.training_loop(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
r["xla_flags"] = os.environ.get("XLA_FLAGS", "")
print(json.dumps(r))
