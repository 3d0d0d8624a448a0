"""Write the JSON Schema of ``llm-handover run --json``:

    PYTHONPATH=src python -m llm_handover.pipeline.schema > docs/run_result.schema.json
"""

from __future__ import annotations

import json
import sys

from llm_handover.pipeline.result import run_result_schema

if __name__ == "__main__":
    sys.stdout.write(json.dumps(run_result_schema(), indent=1) + "\n")
