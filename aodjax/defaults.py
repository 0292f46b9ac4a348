"""The one home of what every layer shares by default: where the synthetic default's data lives, and the
papers' scan splits.

DATA is the working folder's data/: the configs name their data by paths relative to the working folder
(data/bundles/synthetic-avd), and `aodjax precompute`, the env library and the benchmarks read and write
the same places. Run from the project's folder, or name other data explicitly (a config's [data], `bundle=`).
"""

import dataclasses
from pathlib import Path


@dataclasses.dataclass(frozen=True)
class DataPaths:
    """The folders of the synthetic default's data under one root (DATA, or a smoke run's)."""
    root: Path

    @property
    def synthetic_avd(self) -> Path:             # the rendered AVD scan folders
        return self.root / "synthetic-avd"

    @property
    def synthetic_avd_objects(self) -> Path:     # their object images
        return self.root / "synthetic-avd-objects"

    @property
    def avd_bundle(self) -> Path:                # precompute's arrays of them
        return self.root / "bundles" / "synthetic-avd"

    @property
    def synthetic_germs(self) -> Path:           # the rendered GERMS tracks
        return self.root / "synthetic-germs"

    @property
    def germs_beliefs(self) -> Path:             # their belief files, in the public format
        return self.root / "germs-beliefs" / "synthetic-germs"


DATA = Path("data")
DATA_PATHS = DataPaths(DATA)
AVD_BUNDLE, GERMS_BELIEFS, SYNTHETIC_GERMS = DATA_PATHS.avd_bundle, DATA_PATHS.germs_beliefs, DATA_PATHS.synthetic_germs

# The TAM paper's split (Sec. 4.1).
TAM_TRAIN_SCANS = ("Home_001_1", "Home_002_1", "Home_003_1", "Home_004_1", "Home_004_2", "Home_005_1",
                   "Home_006_1", "Home_008_1", "Home_014_1", "Home_014_2")
TAM_TEST_SCANS = ("Home_001_2", "Home_005_2")
# The history paper's official splits (docs/decisions.md D1.3): each one's test scans; the other 11 of the 14 train.
HISTORY_SPLITS = {
    1: ("Home_001_1", "Home_001_2", "Home_008_1"),
    2: ("Home_003_1", "Home_003_2", "Office_001_1"),
    3: ("Home_002_1", "Home_014_1", "Home_014_2"),
}
