import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

# Significance of each statistical test; every test corrects for its own multiple comparisons.
ALPHA = 1e-3
