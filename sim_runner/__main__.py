"""``python -m sim_runner``: ObjectGoal evaluation of the server, as a robot would use it.

    python -m sim_runner eval --quick                       # the README's main job
    python -m sim_runner eval --method vlv --method topological_exploration \\
        --split test --episodes 200 --workers 2 --out runs/test200
    python -m sim_runner episodes --split test --episodes 1075 --out episodes/test.json.gz
    python -m sim_runner eval --ray --workers 4 --episodes 200   # episodes as Ray tasks

The commands and their options: sim_runner.commands (one module per command).
"""

from __future__ import annotations

import sys

from sim_runner.commands import main

if __name__ == "__main__":
    sys.exit(main())
