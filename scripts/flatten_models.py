"""Fit the packaged tree classifiers on their packaged samples and write them as flat arrays beside them.

    python3 scripts/flatten_models.py

* ``perception/class_priors_forest.npz`` -- grounding's size/shape baseline (extra trees) fitted on
  ``perception/class_priors.json`` (``benchmarks/fit_class_priors.py`` rebuilds the samples);
* ``perception/class_priors_net_forest.npz`` -- grounding's ``shape-net-trees`` (size/shape features and the
  learned shape head's posteriors) fitted on ``perception/class_priors_net.json`` (``fit_class_priors.py --net``);
* ``perception/merge_model.npz`` -- the learned region merge fitted on ``perception/merge_pairs.json``
  (``benchmarks/fit_merge_model.py`` rebuilds the samples).

Each file records the SHA-256 of the samples it was fitted on; at run time a file whose hash does not
match is ignored (the model is then fitted at first use, a few seconds), and
``tests/perception/test_flat_models.py`` fails until this script is run again. Needs scikit-learn (a
dependency); the run takes a few seconds.
"""

from __future__ import annotations

import sys
import time
from importlib import resources
from pathlib import Path


def main() -> int:
    from llm_handover.core.flat_models import flatten, save_flat
    from llm_handover.perception import grounding as G
    from llm_handover.perception import instances as I

    pkg = Path(str(resources.files("llm_handover.perception")))
    t0 = time.perf_counter()
    priors = (pkg / "class_priors.json").read_text()
    out = save_flat(pkg / G.PRIORS_FOREST_FILE, flatten(G._trees(None)), priors, samples="class_priors.json")
    print(f"{out}: {out.stat().st_size / 1e6:.2f} MB")
    net_priors = (pkg / G.PRIORS_FILES[G.NET_TREES]).read_text()
    out = save_flat(pkg / G.FOREST_FILES[G.NET_TREES], flatten(G._trees(None, G.NET_TREES)), net_priors,
                    samples=G.PRIORS_FILES[G.NET_TREES])
    print(f"{out}: {out.stat().st_size / 1e6:.2f} MB")
    pairs = (pkg / "merge_pairs.json").read_text()
    clf, columns, learner = I.fit_merge_classifier(pairs)
    out = save_flat(pkg / I.MERGE_MODEL_FILE, flatten(clf), pairs, samples="merge_pairs.json", learner=learner,
                    features=[I.PAIR_FEATURES[c] for c in columns])
    print(f"{out}: {out.stat().st_size / 1e6:.2f} MB; {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
