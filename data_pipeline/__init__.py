"""Stage 1 of trackrl: human hand and object motion from DexYCB -> ``human_motion.mcap``.

Run: ``python -m data_pipeline`` (synthetic DexYCB-layout data by default) or
``python -m data_pipeline source=dexycb source.root=/data/dex-ycb``. Later stages call
:func:`human_motion_artifact`; the artifact's contents are documented in :mod:`data_pipeline.schema`.
"""

from data_pipeline.build import build_human_motion, human_motion_artifact, stage_key
from data_pipeline.schema import SCHEMA_VERSION, STAGE

__all__ = ["build_human_motion", "human_motion_artifact", "stage_key", "SCHEMA_VERSION", "STAGE"]
