"""A DBoW2 ORB vocabulary for ORB-SLAM3, built from the project's own images (GPL-3.0, see LICENSE).

ORB-SLAM3 needs a bag-of-words vocabulary (Gálvez-López & Tardós, "Bags of binary words for fast
place recognition in image sequences", IEEE T-RO 28(5), 2012). The upstream ``ORBvoc.txt`` is fetched
from a code host at first use and cannot be downloaded offline, so this builds one the way DBoW2's
``TemplatedVocabulary::create`` does, in numpy:

- ORB descriptors (OpenCV, 32 bytes) of every training image; one image is one document;
- hierarchical k-medians on the binary descriptors, k branches and L levels below the root
  (``HKmeansStep``): k-means++ seeding, assignment by Hamming distance (the first centre wins a tie,
  as DBoW2's strict ``<``), centres by the bitwise majority of ``FORB::meanValue`` (a bit is set when
  at least ceil(n/2) members have it), until the assignment no longer changes (capped at
  ``MAX_ITERATIONS``); a node with at most k descriptors gets one child per descriptor, a child with
  one descriptor is a leaf, and level L is leaves only. Unlike DBoW2, a cluster that loses all its
  members is dropped (DBoW2 would keep a node with an empty descriptor);
- TF-IDF weights (``setNodeWeights``): a word's weight is ln(N / N_i), N documents and N_i those with
  a descriptor that descends to the word (descending the finished tree by the nearest child, as
  ``transform`` does); inner nodes weigh 0; L1 scoring.

The text file is what ``TemplatedVocabulary::loadFromTextFile`` (ORB-SLAM3's Thirdparty/DBoW2)
reads: a header ``k L scoring weighting`` (``10 5 0 0``: L1_NORM, TF_IDF), then one line per node
but the root, in id order 1, 2, …: ``parent_id is_leaf d0 … d31 weight``. The loader's own rules,
which ``check_text`` tests: k in 0..20, L in 1..10, scoring 0..5, weighting 0..3; a parent precedes
its children; a node is flagged leaf exactly when it has no children (``transform`` descends until
``children.empty()`` and reads the word id, so a childless inner node would be a word without an id);
the file does not end in a newline (the loader reads one more, empty, line as a node with an
undefined parent); and the node count, root included, stays within (k^(L+1) − 1)/(k − 1), the
capacity it reserves, or its word pointers into the node vector dangle after a reallocation.

ORB-SLAM3 groups features for matching by the node ``levelsup = 4`` above the word, i.e. at level
L − 4: with L = 4 that is the root and every match turns brute force; L = 5 (level 1) is the least
that works. Built deterministically (seeded generator, fixed image order and OpenCV version of the
lock), so the same inputs give the same bytes; ``cached_build`` keeps it under a name hashed from its
inputs and parameters and rebuilds only when they change.

    .venv-peers/bin/python peers/orbslam3/vocabulary.py --out-dir build/peers IMAGE [IMAGE ...]

prints the path of the (cached or new) vocabulary.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

DESCRIPTOR_BYTES = 32  # FORB::L
MAX_ITERATIONS = 30
L1_NORM, TF_IDF = 0, 0  # DBoW2's ScoringType and WeightingType enums


@dataclass(frozen=True)
class Params:
    k: int = 10
    levels: int = 5
    seed: int = 0
    features_per_image: int = 1000  # ORB features per image (ORB-SLAM3's ORBextractor.nFeatures)
    scale_factor: float = 1.2
    pyramid_levels: int = 8
    long_side_px: int = 768  # images are resized so their longer side is this (the rig's width)


@dataclass
class Vocabulary:
    """Nodes in id order, the root (id 0) included: parent, leaf flag, descriptor, weight."""

    k: int
    levels: int
    parent: np.ndarray  # int, parent[0] = -1
    is_leaf: np.ndarray  # bool
    descriptors: np.ndarray  # n x 32 uint8 (row 0, the root, is zeros)
    weight: np.ndarray  # float


def image_descriptors(path: str | os.PathLike, params: Params = Params()) -> np.ndarray:
    """ORB descriptors (n x 32 uint8) of one image file, grey, resized to ``long_side_px``."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"cannot read image {path}")
    scale = params.long_side_px / max(image.shape)
    if abs(scale - 1.0) > 1e-9:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    orb = cv2.ORB_create(nfeatures=params.features_per_image, scaleFactor=params.scale_factor,
                         nlevels=params.pyramid_levels)
    _, descriptors = orb.detectAndCompute(image, None)
    if descriptors is None:
        return np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
    return descriptors


def _words(d: np.ndarray) -> np.ndarray:
    """n x 32 uint8 -> n x 4 uint64 (for XOR + popcount Hamming distances)."""
    return np.ascontiguousarray(d).view(np.uint64).reshape(len(d), 4)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamming distances between the rows of a (n x 4 uint64) and b (m x 4 uint64): n x m."""
    return np.bitwise_count(a[:, None, :] ^ b[None, :, :]).sum(axis=2, dtype=np.int32)


def majority(bits: np.ndarray) -> np.ndarray:
    """FORB::meanValue of the rows of ``bits`` (n x 256 unpacked): a bit is set when at least
    ceil(n/2) rows have it. Returns 32 uint8."""
    n = len(bits)
    return np.packbits(bits.sum(axis=0) >= n // 2 + n % 2)


def _kmeanspp(words: np.ndarray, k: int, rng: np.random.Generator) -> list[int]:
    """Indices of k-means++ seeds (DBoW2's initiateClustersKMpp, weights D(x), not D(x)²: DBoW2
    samples by the distance itself)."""
    chosen = [int(rng.integers(len(words)))]
    nearest = hamming(words, words[chosen[-1:]])[:, 0].astype(np.float64)
    while len(chosen) < k:
        total = nearest.sum()
        if total <= 0:
            break  # all the rest coincide with a chosen centre
        chosen.append(int(np.searchsorted(np.cumsum(nearest), rng.uniform(0, total))))
        chosen[-1] = min(chosen[-1], len(words) - 1)
        nearest = np.minimum(nearest, hamming(words, words[chosen[-1:]])[:, 0])
    return chosen


def _kmedians(descriptors: np.ndarray, k: int, rng: np.random.Generator):
    """(centres m x 32 uint8, labels) of one HKmeansStep; m <= k, no cluster empty."""
    words = _words(descriptors)
    centres = descriptors[_kmeanspp(words, k, rng)]
    bits = np.unpackbits(descriptors, axis=1)
    labels = None
    for _ in range(MAX_ITERATIONS):
        new = np.argmin(hamming(words, _words(centres)), axis=1)
        if labels is not None and np.array_equal(new, labels):
            break
        labels = new
        keep = np.flatnonzero(np.bincount(labels, minlength=len(centres)))
        if len(keep) < len(centres):
            labels = None  # a centre lost its members: relabel against the surviving ones
        centres = np.stack([majority(bits[new == c]) for c in keep])
    labels = np.argmin(hamming(words, _words(centres)), axis=1)
    used = np.unique(labels)
    remap = np.full(len(centres), -1)
    remap[used] = np.arange(len(used))
    return centres[used], remap[labels]


def build(documents: list[np.ndarray], params: Params = Params()) -> Vocabulary:
    """The vocabulary of ``documents`` (one n_i x 32 uint8 array per training image)."""
    k, levels = params.k, params.levels
    rng = np.random.default_rng(params.seed)
    all_descriptors = np.concatenate(documents)
    parent, is_leaf, node_descriptors = [-1], [False], [np.zeros(DESCRIPTOR_BYTES, np.uint8)]
    # breadth first over (node, its descriptors, its level): ids grow level by level, so a parent
    # always precedes its children, as the loader needs
    queue = [(0, all_descriptors, 1)]
    head = 0
    while head < len(queue):
        node, descriptors, level = queue[head]
        head += 1
        if len(descriptors) <= k:
            centres, labels = descriptors, np.arange(len(descriptors))
        else:
            centres, labels = _kmedians(descriptors, k, rng)
        for c, centre in enumerate(centres):
            child = len(parent)
            members = descriptors[labels == c]
            parent.append(node)
            node_descriptors.append(centre)
            leaf = level >= levels or len(members) <= 1
            is_leaf.append(leaf)
            if not leaf:
                queue.append((child, members, level + 1))
    vocabulary = Vocabulary(k, levels, np.array(parent), np.array(is_leaf),
                            np.stack(node_descriptors), np.zeros(len(parent)))
    # TF-IDF: ln(N / N_i) over the documents, each descriptor descending the finished tree
    words = [np.unique(transform(vocabulary, d)) for d in documents if len(d)]
    counts = np.bincount(np.concatenate(words), minlength=len(parent))
    with np.errstate(divide="ignore"):
        idf = np.where(counts > 0, np.log(len(words) / np.maximum(counts, 1)), 0.0)
    vocabulary.weight = np.where(vocabulary.is_leaf, idf, 0.0)
    return vocabulary


def _children(vocabulary: Vocabulary) -> np.ndarray:
    """n_nodes x k table of child ids in id order, -1 where there is none."""
    n = len(vocabulary.parent)
    table = np.full((n, vocabulary.k), -1, np.int64)
    children = np.argsort(vocabulary.parent[1:], kind="stable") + 1  # by parent, then by id
    parents = vocabulary.parent[children]
    slot = np.arange(len(children)) - np.searchsorted(parents, parents)  # rank among siblings
    table[parents, slot] = children
    return table


def transform(vocabulary: Vocabulary, descriptors: np.ndarray) -> np.ndarray:
    """The leaf node id each descriptor descends to (DBoW2's transform: nearest child, first on a
    tie, until a node without children)."""
    table = _children(vocabulary)
    node_words = _words(vocabulary.descriptors)
    words = _words(descriptors)
    current = np.zeros(len(descriptors), np.int64)
    while True:
        children = table[current]
        active = children[:, 0] >= 0
        if not active.any():
            return current
        ids = children[active]
        distance = np.bitwise_count(words[active][:, None, :] ^ node_words[np.maximum(ids, 0)]
                                    ).sum(axis=2)
        distance[ids < 0] = np.iinfo(distance.dtype).max
        current[active] = ids[np.arange(len(ids)), np.argmin(distance, axis=1)]


def to_text(vocabulary: Vocabulary) -> str:
    """The text of ``saveToTextFile``, without the final newline (see the module docstring)."""
    lines = [f"{vocabulary.k} {vocabulary.levels} {L1_NORM} {TF_IDF}"]
    for node in range(1, len(vocabulary.parent)):
        digits = " ".join(map(str, vocabulary.descriptors[node].tolist()))
        lines.append(f"{vocabulary.parent[node]} {int(vocabulary.is_leaf[node])} {digits} "
                     f"{vocabulary.weight[node]:.6g}")
    return "\n".join(lines)


def check_text(text: str) -> dict:
    """Check a vocabulary text against the rules of ORB-SLAM3's ``loadFromTextFile`` and
    ``transform`` (module docstring). Returns counts; raises ValueError naming the broken rule."""
    if text.endswith("\n"):
        raise ValueError("the file ends in a newline: the loader would add a node with an "
                         "undefined parent")
    lines = text.split("\n")
    header = lines[0].split()
    if len(header) != 4:
        raise ValueError(f"header {lines[0]!r} is not 'k L scoring weighting'")
    k, levels, scoring, weighting = map(int, header)
    if not (0 <= k <= 20 and 1 <= levels <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
        raise ValueError(f"header {lines[0]!r} out of the loader's ranges")
    capacity = (k ** (levels + 1) - 1) // (k - 1)
    n_nodes = len(lines)  # the node lines plus the root
    if n_nodes > capacity:
        raise ValueError(f"{n_nodes} nodes (root included) exceed the {capacity} the loader "
                         f"reserves for k={k}, L={levels}: word pointers would dangle")
    children = np.zeros(n_nodes, np.int64)
    leaf = np.zeros(n_nodes, bool)
    depth = np.zeros(n_nodes, np.int64)
    for node, line in enumerate(lines[1:], start=1):
        fields = line.split()
        if len(fields) != 2 + DESCRIPTOR_BYTES + 1:
            raise ValueError(f"node {node}: {len(fields)} fields, not parent, leaf, "
                             f"{DESCRIPTOR_BYTES} bytes and a weight")
        parent, flag = int(fields[0]), int(fields[1])
        if not 0 <= parent < node:
            raise ValueError(f"node {node}: parent {parent} is not an earlier node")
        if leaf[parent]:
            raise ValueError(f"node {node}: its parent {parent} is flagged a leaf")
        values = [int(v) for v in fields[2:2 + DESCRIPTOR_BYTES]]
        if min(values) < 0 or max(values) > 255:
            raise ValueError(f"node {node}: descriptor byte out of 0..255")
        weight = float(fields[-1])
        if not np.isfinite(weight) or weight < 0:
            raise ValueError(f"node {node}: weight {weight} is not finite and non-negative")
        children[parent] += 1
        leaf[node] = flag > 0
        depth[node] = depth[parent] + 1
        if children[parent] > k:
            raise ValueError(f"node {parent} has more than k={k} children")
        if depth[node] > levels:
            raise ValueError(f"node {node} is deeper than L={levels}")
    inner_childless = np.flatnonzero(~leaf & (children == 0))
    inner_childless = inner_childless[inner_childless > 0]
    if len(inner_childless):
        raise ValueError(f"node {inner_childless[0]} is not flagged a leaf but has no children")
    if children[0] == 0:
        raise ValueError("the root has no children")
    return {"k": k, "levels": levels, "nodes": n_nodes, "words": int(leaf.sum()),
            "capacity": capacity, "root_children": int(children[0])}


def inputs_hash(paths: list[str | os.PathLike], params: Params) -> str:
    """SHA-256 of the training images (name and bytes, in order), the parameters, this file and
    the OpenCV version: what the vocabulary depends on."""
    digest = hashlib.sha256()
    digest.update(json.dumps(asdict(params), sort_keys=True).encode())
    digest.update(Path(__file__).read_bytes())
    digest.update(cv2.__version__.encode())
    for path in paths:
        digest.update(Path(path).name.encode())
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()


def cached_build(paths: list[str | os.PathLike], out_dir: str | os.PathLike,
                 params: Params = Params(), log=print) -> Path:
    """``out_dir/orbvoc-<hash>.txt``: built if absent, else the cached one."""
    out_dir = Path(out_dir)
    target = out_dir / f"orbvoc-{inputs_hash(paths, params)[:16]}.txt"
    if target.is_file():
        return target
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    documents = [image_descriptors(p, params) for p in paths]
    described = time.perf_counter()
    vocabulary = build(documents, params)
    text = to_text(vocabulary)
    counts = check_text(text)
    fd, partial = tempfile.mkstemp(dir=out_dir, prefix=".orbvoc.", suffix=".partial")
    with os.fdopen(fd, "w") as file:
        file.write(text)
    os.chmod(partial, 0o644)
    os.replace(partial, target)
    log(f"vocabulary {target.name}: {sum(map(len, documents))} descriptors from {len(paths)} "
        f"images ({described - start:.1f} s), {counts['nodes']} nodes, {counts['words']} words, "
        f"k={params.k} L={params.levels}, built in {time.perf_counter() - described:.1f} s, "
        f"{target.stat().st_size / 1e6:.1f} MB")
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("images", nargs="*", help="training images (one document each)")
    parser.add_argument("--list", help="a file with one training image path per line")
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--k", type=int, default=Params.k)
    parser.add_argument("--levels", type=int, default=Params.levels)
    parser.add_argument("--seed", type=int, default=Params.seed)
    parser.add_argument("--features", type=int, default=Params.features_per_image)
    args = parser.parse_args(argv)
    paths = list(args.images)
    if args.list:
        paths += [line.strip() for line in Path(args.list).read_text().splitlines() if line.strip()]
    if not paths:
        parser.error("no training images")
    params = Params(k=args.k, levels=args.levels, seed=args.seed,
                    features_per_image=args.features)
    print(cached_build(paths, args.out_dir, params, log=lambda m: print(m, file=sys.stderr)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
