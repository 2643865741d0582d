"""`python -m microvib.credentials new FILE | check [FILE]`: the command line of the lab's
credentials (the module itself is microvib.proto.credentials)."""

import sys

from microvib.proto.credentials import main

if __name__ == "__main__":
    sys.exit(main())
