"""The integrity pass of precompute: every input image read before any expensive work, every bad one
listed at once.

An interrupted download or unpack of AVD leaves missing, truncated or corrupt images; met one at a time by
the feature pass, each would cost a run. Before the backbone trains, this pass decodes (in threads: OpenCV
releases the GIL) every RGB JPEG and depth PNG of the views, checks both against the scan's image size,
and decodes every object image. The decode is the feature pass's own (features.read_image_file: the end
marker, then a full decode), so what passes here reads there. docs/decisions.md D1.5 says why a full decode.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tqdm import tqdm

from aodjax.atomic import write_text_atomic
from aodjax.graph import ViewGraph
from precompute.detector import object_images
from precompute.features import ImageError, read_image_file, read_view_image

SHOWN_IN_ERROR = 3      # bad files named in the error line; the list file has them all
METHOD = "every RGB, depth and object image decoded (JPEG/PNG end marker, full decode), sizes against image_size"


class IntegrityError(ValueError):
    """Input images missing or damaged; the one-line message names the first and the file listing all."""


def bad_files_list(bundle: str | os.PathLike) -> Path:
    """Where the pass lists the bad files of a bundle's inputs: `<bundle>.bad-files.txt` beside the bundle
    (never inside it: a failed run leaves the previous bundle as it was)."""
    bundle = Path(bundle)
    return bundle.with_name(bundle.name + ".bad-files.txt")


def check_input_files(root, graph: ViewGraph, objects_root, bad_files: Path, workers: int = 2,
                      progress: bool = True) -> dict:
    """Read every RGB and depth image of `graph`'s views under AVD root `root` and every object image of
    objects_root (None: none). Any bad: IntegrityError, every problem (one line per file) written to
    `bad_files`; none: a stale `bad_files` of an earlier run removed. Returns meta.json's record."""
    root = Path(root)
    checks = [(read_view_image, (root, graph, view, kind)) for view in range(graph.num_views) for kind in ("rgb", "depth")]
    if objects_root is not None:
        checks += [(read_image_file, (path, "rgb")) for path, _, _ in object_images(objects_root)]

    def problem(check) -> str | None:
        read, args = check
        try:
            read(*args)
        except ImageError as e:
            return str(e)
        return None

    problems = []
    with ThreadPoolExecutor(workers) as pool, tqdm(total=len(checks), unit="file", desc="checking input files",
                                                    disable=not progress, smoothing=0.1) as bar:
        for found in pool.map(problem, checks):
            if found:
                problems.append(found)
            bar.update()
    if problems:
        write_text_atomic(bad_files, "".join(f"{line}\n" for line in problems))
        shown = "; ".join(problems[:SHOWN_IN_ERROR]) + ("; ..." if len(problems) > SHOWN_IN_ERROR else "")
        raise IntegrityError(f"{len(problems)} of {len(checks)} input files missing or damaged: {shown} "
                             f"(all {len(problems)} listed in {bad_files})")
    bad_files.unlink(missing_ok=True)
    return {"checked": True, "files": len(checks), "method": METHOD}


SKIPPED = {"checked": False, "note": "skipped on request (--skip-integrity-check, check_files=False): a missing "
                                     "or damaged image is reported when the feature pass reaches it"}
