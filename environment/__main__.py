"""`python -m swarm.environment`: the environment process (swarm.environment.hub.process)."""

import sys

from swarm.environment.hub.process import main

if __name__ == "__main__":
    sys.exit(main())
