"""The one home of what every layer shares by default: where the synthetic default's data lives, and the
papers' scan splits.

DATA is the working folder's data/: the configs name their data by paths relative to the working folder
(data/bundles/synthetic-avd), and `aodjax precompute`, the env library and the benchmarks read and write
the same places. Run from the project's folder, or name other data explicitly (a config's [data], `bundle=`).
"""

from pathlib import Path

DATA = Path("data")
SYNTHETIC_AVD = DATA / "synthetic-avd"                     # the rendered AVD scan folders
SYNTHETIC_AVD_OBJECTS = DATA / "synthetic-avd-objects"     # their object images
AVD_BUNDLE = DATA / "bundles" / "synthetic-avd"            # precompute's arrays of them
SYNTHETIC_GERMS = DATA / "synthetic-germs"                 # the rendered GERMS tracks
GERMS_BELIEFS = DATA / "germs-beliefs" / "synthetic-germs"  # their belief files, in the public format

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
