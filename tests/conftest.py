import os
import sys

# tests/reference.py is imported as a plain module by the tests beside it.
sys.path.insert(0, os.path.dirname(__file__))
