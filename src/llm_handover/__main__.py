"""``python -m llm_handover`` = ``llm-handover``."""

import sys

from llm_handover.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
