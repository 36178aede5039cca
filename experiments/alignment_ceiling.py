"""The best alignment any reward could reach on an annotated set: the oracle progress as the potential.

``phirl alignment`` compares a reward's segment returns and potentials with *annotated* progress, and the
annotators are noisy and biased (``phirl_gym.data.annotators``). This script scores the env's own oracle
progress against the same labels, at the same boundaries: the segment ρ and potential ρ of a reward whose
potential were the oracle and whose ``g`` were 0. No learned reward can be expected above it.

    python experiments/alignment_ceiling.py --dataset mh_heldout.hdf5 \
        --annotations mh_heldout_annotations.json
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy import stats

from phirl_gym.data import load_annotations, read_robomimic
from phirl_gym.data.annotate import oracle_at_boundaries


def main() -> None:
    """Print the oracle's segment ρ and potential ρ against the annotations (JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--annotations", required=True)
    args = parser.parse_args()
    dataset = read_robomimic(args.dataset)
    annotations = load_annotations(args.annotations)
    annotations.validate_against(dataset)
    truth = oracle_at_boundaries(args.dataset, dataset, {a.demo: a.boundaries() for a in annotations})
    oracle = [truth[name] for name in annotations.demos]
    labels = [np.asarray(ann.progress(), np.float64) for ann in annotations]
    gains = [np.concatenate([np.diff(x) for x in values]) for values in (oracle, labels)]
    levels = [np.concatenate(values) for values in (oracle, labels)]
    result = {
        "demos": len(labels),
        "segment_rho_ceiling": float(stats.spearmanr(*gains).statistic),
        "potential_rho_ceiling": float(stats.spearmanr(*levels).statistic),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
