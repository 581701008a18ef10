"""The procedural library as a source: ``assets.procedural`` names the categories and how many
seeded instances of each; objects are built in metres, z up. Instance 0 of a generator with a
reference object (``exact_first_instance``, e.g. the real-task sets) is that object."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from assemlm.assets.adapters.base import Adapter, ObjectRef, RawObject
from assemlm.assets.procedural import GENERATORS
from assemlm.seeding import stable_seed

LICENSE = "Apache-2.0"
ATTRIBUTION = "AssemLM procedural library"


def instance_seed(base_seed: int, category: str, index: int) -> int:
    """The stable seed of procedural instance ``index`` of ``category`` under ``params.seed``."""
    return stable_seed(base_seed, "procedural", category, index)


class ProceduralAdapter(Adapter):
    name = "procedural"
    needs_path = False

    def options(self, raw: Any) -> Any:
        return raw  # the validated ProceduralConfig section itself

    def discover(self, root: Path, options: Any, seed: int) -> list[ObjectRef]:
        refs = []
        for category in options.categories:
            path = Path(GENERATORS[category].source_file)
            for i in range(options.instances_per_category):
                refs.append(ObjectRef(f"{category}_{i:05d}", category, path, (i, instance_seed(seed, category, i))))
        return refs

    def load(self, ref: ObjectRef, options: Any) -> RawObject:
        generator = GENERATORS[ref.category]
        index, seed = ref.key
        exact = index == 0 and generator.exact_first_instance
        obj = generator.generate(None if exact else np.random.default_rng(seed))
        return RawObject(
            object_id=ref.object_id,
            category=obj.category,
            macro_category=obj.macro_category,
            parts=obj.parts,
            up="z",
            metres_per_unit=1.0,
            license=LICENSE,
            attribution=ATTRIBUTION,
            files=[str(ref.path)],
            order=obj.order,
        )


ADAPTER = ProceduralAdapter()
