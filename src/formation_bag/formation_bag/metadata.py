"""metadata.yaml (rosbag2 ``bagfile_information``, version 9) and the storage files of a bag.

One rule for each: which files a bag consists of (:func:`storage_files`: the files metadata.yaml
lists, in its order, then any other ``*.mcap`` of the directory by split index, as rosbag2 names
its splits ``<bag>_<n>.mcap``), how metadata.yaml is read (:func:`read_metadata`, never raising
for a broken file: a damaged bag is still to be read), what its topics say
(:func:`metadata_topics`), QoS in the version-9 form (:func:`normalize_qos`), and how it is
written (:func:`write_atomically`: a reader or a crash sees the old or the new file, never half).
"""

from __future__ import annotations

import os
import pathlib
import re
from dataclasses import dataclass, field

import yaml

from .errors import NotABagError

ROSBAG2_VERSION = 9
METADATA_FILE = 'metadata.yaml'
STORAGE_SUFFIX = '.mcap'
_SPLIT_INDEX = re.compile(r'^(.*)_(\d+)$')


#: libyaml's emitter and parser where PyYAML has them: the same text and data, 4-6x faster (a
#: 500-robot bag's 1.4 MB metadata.yaml: dumped in 0.29 s instead of 1.1 s, read in 0.39 s instead
#: of 2.2 s), which matters to a recorder rewriting it and a runner reading it while a run starts.
_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def load_yaml(text: str):
    """``yaml.safe_load`` with libyaml's parser where PyYAML has it."""
    return yaml.load(text, Loader=_LOADER)  # noqa: S506 (a safe loader)


def dump_yaml(data) -> str:
    """YAML as rosbag2 writes it (block style, keys in insertion order)."""
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


def write_atomically(path: str | os.PathLike, text: str) -> None:
    """Replace ``path`` by ``text`` so that a reader (or a crash) sees the old or the new file, never half."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text, encoding='utf-8')
    os.replace(tmp, path)


# --- QoS in rosbag2's version-9 form ----------------------------------------------------------------

# rmw enum values (metadata version <= 8 stores integers) -> version-9 names.
_POLICY_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown', 4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown', 4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 2: 'manual_by_node', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


def normalize_qos(profiles) -> list[dict]:
    """``offered_qos_profiles`` as rosbag2 version 9 writes it: a list of dicts, lower-case policy names.

    Accepts the version-9 list, the version <= 8 YAML string (integer policies), or ''/None (no
    profiles). Raises ``ValueError`` on text that is not such a list.
    """
    if profiles in (None, '', []):
        return []
    if isinstance(profiles, str):
        try:
            profiles = load_yaml(profiles)
        except yaml.YAMLError as exc:
            raise ValueError(f'offered_qos_profiles is not YAML: {exc}') from None
        if profiles is None:
            return []
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise ValueError(f'offered_qos_profiles must be a list of QoS dicts, got {profiles!r}')
    out = []
    for profile in profiles:
        q = dict(profile)
        for key, names in _POLICY_NAMES.items():
            value = q.get(key)
            if isinstance(value, int) and not isinstance(value, bool):
                q[key] = names.get(value, 'unknown')
            elif isinstance(value, str):
                q[key] = value.lower()
        out.append(q)
    return out


# --- reading metadata.yaml --------------------------------------------------------------------------

def read_metadata(bag: str | os.PathLike) -> tuple[dict | None, str | None]:
    """``(rosbag2_bagfile_information, None)``, or ``(None, why not)`` if metadata.yaml is absent or broken.

    ``bag`` is the bag directory; a bare ``.mcap`` file has no metadata (``(None, 'metadata.yaml
    is missing')``).
    """
    path = pathlib.Path(bag) / METADATA_FILE
    if not path.is_file():
        return None, 'metadata.yaml is missing'
    try:
        info = load_yaml(path.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        if not isinstance(info, dict):
            raise TypeError('not a mapping')
        return info, None
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        return None, f'metadata.yaml is unreadable: {type(exc).__name__}: {exc}'


@dataclass(frozen=True)
class TopicMetadata:
    """One entry of ``topics_with_message_count``."""

    name: str
    msgtype: str                            # 'pkg/msg/Type' ('' if absent)
    count: int                              # message_count as metadata.yaml states it
    qos: list[dict] = field(default_factory=list)   # offered_qos_profiles, version-9 dicts
    type_hash: str = ''                     # type_description_hash ('RIHS01_...' or '')
    serialization_format: str = 'cdr'


def metadata_topics(info: dict | None) -> dict[str, TopicMetadata]:
    """The topics metadata.yaml lists, by name (empty if none); malformed entries are skipped."""
    out: dict[str, TopicMetadata] = {}
    for entry in (info or {}).get('topics_with_message_count') or []:
        try:
            tm = entry['topic_metadata']
            out[tm['name']] = TopicMetadata(
                name=tm['name'], msgtype=tm.get('type', '') or '', count=int(entry.get('message_count', 0)),
                qos=normalize_qos(tm.get('offered_qos_profiles')), type_hash=tm.get('type_description_hash', '') or '',
                serialization_format=tm.get('serialization_format', 'cdr') or 'cdr')
        except (KeyError, TypeError, ValueError, AttributeError):
            continue
    return out


# --- the storage files --------------------------------------------------------------------------------

def split_index(file: str | os.PathLike) -> int | None:
    """``n`` of a rosbag2 split file name ``<bag>_<n>.mcap``; None for other names."""
    match = _SPLIT_INDEX.match(pathlib.Path(file).stem)
    return int(match.group(2)) if match else None


def _split_order(file: pathlib.Path) -> tuple[str, int, str]:
    match = _SPLIT_INDEX.match(file.stem)
    return (match.group(1), int(match.group(2)), file.name) if match else (file.stem, -1, file.name)


def storage_files(bag: str | os.PathLike, info: dict | None = None) -> list[pathlib.Path]:
    """The MCAP files of ``bag``, in the bag's order.

    For a directory: the files metadata.yaml lists (``relative_file_paths``, in its order; ``info``
    if given, else read here), then every other ``*.mcap`` file of the directory by split index
    (``bag_2.mcap`` before ``bag_10.mcap``): a file the metadata does not list yet (a recorder
    killed before rewriting it) is still part of the bag. A listed file may be missing on disk
    (callers report it). For an ``.mcap`` file: the file itself.

    Raises :class:`NotABagError` if ``bag`` does not exist, is not MCAP, or holds no MCAP file.
    """
    bag = pathlib.Path(bag)
    if not bag.exists():
        raise NotABagError(f'bag {str(bag)!r} does not exist')
    if bag.is_file():
        if bag.suffix != STORAGE_SUFFIX:
            raise NotABagError(f'{str(bag)!r} is not a bag: expected a rosbag2 directory or an .mcap file')
        return [bag]
    if info is None:
        info, _ = read_metadata(bag)
    storage = (info or {}).get('storage_identifier', 'mcap')
    if info and storage != 'mcap':
        raise NotABagError(f'bag {str(bag)!r} uses storage {storage!r}: only MCAP bags are supported')
    listed = [bag / pathlib.PurePath(str(p)) for p in (info or {}).get('relative_file_paths') or []]
    files = [p for p in listed if p.suffix == STORAGE_SUFFIX]
    files += sorted((p for p in bag.glob('*' + STORAGE_SUFFIX) if p not in files), key=_split_order)
    if not files:
        raise NotABagError(f'{str(bag)!r} holds no MCAP file' +
                           ('' if info else ' and no metadata.yaml: it is not a rosbag2 bag'))
    return files


def looks_like_bag(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an ``.mcap`` file or a directory with metadata.yaml or an ``.mcap`` file."""
    path = pathlib.Path(path)
    if path.is_file():
        return path.suffix == STORAGE_SUFFIX
    return path.is_dir() and ((path / METADATA_FILE).is_file() or any(path.glob('*' + STORAGE_SUFFIX)))
