"""experiments/ on the import path, for the tests of bench.py and reproduce.py."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "experiments"))
