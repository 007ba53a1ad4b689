"""The three CityFlow cities of the CAID paper's Table 1, shipped gzip-compressed, with their provenance.

Each file is the byte-for-byte original, gzip-compressed (``gzip -9 -n``); :func:`dataset_files`
checks the SHA-256 of the decompressed bytes against the original's before a task reads it.
The originals come from PyTSC (rbokade/pytsc @88c0805, ``pytsc/scenarios/cityflow/``, MIT
licence, (c) 2021 Rohit Bokade), which took them from the Traffic Signal Control benchmark
datasets released with CoLight/PressLight (Wei et al., KDD 2019 / CIKM 2019), also copied in
LibSignal (``data/raw_data/``) and LLMTSCS (``data/``). See ``PROVENANCE.md`` beside this file.

To use other copies (or the same files on a machine where the package data was stripped),
place ``<roadnet>.json`` and ``<flow>.json`` (or ``.json.gz``) in a folder and point
``$CMARL_CITYFLOW_DATA`` at it, or pass ``roadnet_file=`` and ``flow_file=`` to
``traffic_cityflow``: the checksums below are checked for the named cities either way.
"""

from __future__ import annotations

import gzip
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class CityDataset:
    """One city: its folder, file names and the SHA-256 of each original (uncompressed) file."""

    name: str
    folder: str
    roadnet: str
    flow: str
    roadnet_sha256: str
    flow_sha256: str
    signals: int
    source: str


CITIES: dict[str, CityDataset] = {
    "jinan_3x4": CityDataset(
        "jinan_3x4", "jinan_3x4", "roadnet_3_4.json", "anon_3_4_jinan_real.json",
        "55abc036ac4ac48705301f4cf46ea80d8d88a82abb9ed68404bedb96eb3cf81d",
        "22e0e9a7f9e7005b1d107f1bcedd1aa031d2d59217f7d3fd5559ad4a704d4c3e",
        12, "rbokade/pytsc@88c0805:pytsc/scenarios/cityflow/jinan_3_4/",
    ),
    "hangzhou_4x4": CityDataset(
        "hangzhou_4x4", "hangzhou_4x4", "roadnet_4_4.json", "anon_4_4_hangzhou_real.json",
        "11e2fe89f632e43e81f56ea87a308d544b66f9c5af8a410e16149668d6d376c1",
        "595a6140e6649efe5be1b274eb8b03e8c4029e517c9ac2ad53c9ea556a414213",
        16, "rbokade/pytsc@88c0805:pytsc/scenarios/cityflow/hangzhou_4_4/",
    ),
    "newyork_16x1": CityDataset(
        "newyork_16x1", "newyork_16x1", "roadnet_16_1.json", "anon_16_1_300_newyork_real_1.json",
        "615a8c292e0a7b1a7561a47e38b5faeed2645aaa6571cf38ef4d6187230354f7",
        "2af69fdb8b099f6891d66689c64387a79d524e901c193cae15107ca9614af67c",
        16, "rbokade/pytsc@88c0805:pytsc/scenarios/cityflow/new_york_arterial/ (flow as 8th_ave.json)",
    ),
}  # fmt: skip


class DatasetError(RuntimeError):
    """A city's file is missing or is not the recorded original."""


def _sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _find(folders: list[Path], name: str) -> Path | None:
    for folder in folders:
        for candidate in (folder / name, folder / f"{name}.gz"):
            if candidate.is_file():
                return candidate
    return None


_verified: set[tuple[str, int, int]] = set()


def dataset_files(city: str) -> tuple[Path, Path]:
    """``(roadnet, flow)`` paths of a named city, each checked against its recorded SHA-256.

    Looks in ``$CMARL_CITYFLOW_DATA`` (and its ``<city>/`` sub-folder) first, then in the
    files shipped with the package.

    :raises DatasetError: a file that is missing or whose content is not the original.
    """
    if city not in CITIES:
        raise ValueError(f"city={city!r}: expected one of {sorted(CITIES)}")
    data = CITIES[city]
    folders = []
    override = os.environ.get("CMARL_CITYFLOW_DATA")
    if override:
        folders += [Path(override) / data.folder, Path(override)]
    folders.append(HERE / data.folder)
    out = []
    for name, expected in ((data.roadnet, data.roadnet_sha256), (data.flow, data.flow_sha256)):
        path = _find(folders, name)
        if path is None:
            raise DatasetError(
                f"{city}: {name} not found in {[str(f) for f in folders]}; place the original file "
                f"(from {data.source}) there, or set CMARL_CITYFLOW_DATA to its folder"
            )
        stat = path.stat()
        key = (str(path), stat.st_size, stat.st_mtime_ns)
        if key not in _verified:
            got = _sha256_of(path)
            if got != expected:
                raise DatasetError(
                    f"{city}: {path} has SHA-256 {got} (of its uncompressed bytes), expected {expected}: "
                    f"not the original {name} of {data.source}"
                )
            _verified.add(key)
        out.append(path)
    return out[0], out[1]
