"""``python -m steerlab.affordance [options]``: `cli_main`, then its summary as one JSON line."""

import json

from steerlab.affordance.cli import cli_main

if __name__ == "__main__":
    print(json.dumps(cli_main(), sort_keys=True))
