#!/usr/bin/env python3
"""Linear proxy: can nearest-centroid over the training synonyms name unseen feature words?

For each bowl feature class (5 colours, 2 sizes, 2 shapes) the centroid of the
*training* synonyms' vectors (the ``train:`` lists of ``color_words`` / ``size_words`` /
``shape_words`` in ``crates/mpn-data/src/instruct/words.rs``) is computed, and every unseen
test word is given the class of the nearest centroid, among the classes of its feature.
Vectors are mean-centred per feature (minus the mean of that feature's class centroids)
and compared by cosine similarity; the Euclidean distance (centring-invariant) is
reported too. This is a stand-in for what the network can learn from the training
synonyms alone: if nearest-centroid cannot place "sapphire" with the blue words, a
network that saw only the training words has no linear reason to either.

Word vectors (``--glove-dir``): the shipped GloVe 6B 50d subset (safetensors f16,
``vectors`` 50012 x 50, rows in ``vocab.txt`` order), read with numpy. Grounded part
(``--grounded``, ``--grounded-oov``): ``assets/lexicon/grounded*.tsv`` in one of several
layouts, times a scale s:

* ``lab``:  [is_color, L/100, a/100, b/100, size, is_round, is_square]
* ``hue``:  [is_color, L/100, C/100, cos h, sin h, size, is_round, is_square]
* ``bowl``: [is_color, sim(red) .. sim(pink), size, is_round, is_square], sim(k) =
  exp(-(dE00(word, bowl k) / 25)^2 / 2), bowl sRGB read from ``crates/mpn-sim/src/kinds.rs``
* ``lab+bowl``: ``lab`` followed by the five bowl similarities
* ``bowl-only`` etc. without GloVe (the ``grounded only`` rows) as a reference.

Test words and their classes (never taken from the proxy):

* held-out: the generator's nine held-out feature words, with the generator's class
  (for colours the rule below is shown beside it: XKCD ``magenta`` is as near the red
  bowl as the pink one).
* colour: ``COLOR_TEST``; the class is the
  bowl colour nearest (CIEDE2000) to the word's XKCD/CSS colour, if the second-nearest
  bowl is at least ``MARGIN`` times as far; otherwise the word is ambiguous and not
  scored. ``COLOR_AMBIGUOUS`` lists words left out up front as ambiguous to a person
  (blue-green, purple, orange, ...): they are shown, not scored.
* size / shape: ``SIZE_TEST`` / ``SHAPE_TEST``; the class is the
  lexicon's (WordNet seed cluster / synset / hyponym tree, and -er/-est morphology).
* ``HAND_TEST``: a few words the lexicons are silent about (grounded part zero), with a
  class by hand (reason given); scored separately.
* OOV groups: lexicon words GloVe lacks, as if added to the vocabulary with a zero GloVe
  part; scored separately.

Usage::

    pip install numpy
    python3 scripts/lexicon/proxy.py --out assets/lexicon/proxy.txt
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from instruct_lists import read_instruct  # noqa: E402

MARGIN = 1.25
SIGMA = 25.0

COLOR_TEST = (
    # reds
    "maroon burgundy carmine cranberry strawberry tomato blood wine raspberry merlot rouge "
    # greens
    "mint forest grass moss fern pine shamrock kiwi avocado seaweed spruce evergreen leaf pea "
    "algae apple asparagus celery olive "
    # blues
    "cerulean ultramarine denim ocean sky royal marine blueberry azul midnight "
    # yellows
    "gold canary banana sunflower maize butter saffron custard straw "
    # pinks
    "orchid blush lipstick watermelon rosa"
).split()
COLOR_AMBIGUOUS = (
    # blue-green, purple, orange / brown, pale or grey: no bowl colour a person would pick
    "teal turquoise cyan aqua slate indigo violet purple plum lavender lilac mauve orange "
    "tangerine apricot peach coral mango squash sand wheat auburn rust twilight"
).split()
COLOR_OOV_TEST = (
    "bubblegum carnation cerise vermillion claret dandelion marigold cornflower spearmint "
    "pistachio wintergreen viridian"
).split()
SIZE_TEST = (
    "enormous gigantic colossal immense vast jumbo mammoth oversized sizable sizeable bulky "
    "hulking whopping gargantuan bigger biggest larger largest "
    "wee petite diminutive minuscule microscopic minute smaller smallest tinier tiniest"
).split()
SIZE_OOV_TEST = "humongous teeny teensy smallish biggish largish littler undersized".split()
SHAPE_TEST = "spherical oval elliptical circle cylinder disk rectangle quadrangle".split()
SHAPE_OOV_TEST = (
    "roundish globular ovoid ellipse cubical cuboid boxlike blocky squarish parallelogram "
    "rhombus trapezoid tetragon"
).split()
# Typos a person might make in feature words (one edit each): (typo, intended, edit).
TYPOS = (
    ("saphire", "sapphire", "deletion"),
    ("emrald", "emerald", "deletion"),
    ("scarlett", "scarlet", "insertion"),
    ("magneta", "magenta", "transposition"),
    ("minature", "miniature", "deletion"),
    ("circluar", "circular", "transposition"),
    ("quadrilatral", "quadrilateral", "deletion"),
    ("yelow", "yellow", "deletion"),
    ("sqaure", "square", "transposition"),
    ("lagre", "large", "transposition"),
    ("hug", "huge", "deletion"),
    ("mall", "small", "deletion"),
    ("ground", "round", "insertion"),
    ("blur", "blue", "substitution"),
    ("greed", "green", "substitution"),
    ("tint", "tiny", "substitution"),
    ("pinj", "pink", "substitution"),
)


def edits1(w: str) -> set[str]:
    """Every string one insertion, deletion, substitution or adjacent transposition away."""
    letters = "abcdefghijklmnopqrstuvwxyz"
    splits = [(w[:i], w[i:]) for i in range(len(w) + 1)]
    out = {a + b[1:] for a, b in splits if b}
    out |= {a + b[1] + b[0] + b[2:] for a, b in splits if len(b) > 1}
    out |= {a + c + b[1:] for a, b in splits if b for c in letters}
    out |= {a + c + b for a, b in splits for c in letters}
    out.discard(w)
    return out


HAND_TEST = {
    # word: (feature, class, reason)
    "compact": ("size", "small", "a compact thing takes little space"),
    "angular": ("shape", "square", "of the two shapes, the one with corners"),
    "cubic": ("shape", "square", "cube-like; WordNet's cubic.a.01 only says three-dimensional"),
    "boxed": ("shape", "square", "box-shaped"),
}


# ------------------------------------------------------------------------------ input


def load_glove(d: Path) -> tuple[dict[str, int], np.ndarray]:
    vocab_p, st_p = d / "vocab.txt", d / "glove.6B.50d.subset.safetensors"
    for p in (vocab_p, st_p):
        if not p.is_file():
            raise FileNotFoundError(f"GloVe subset file not found: {p}")
    words = vocab_p.read_text(encoding="utf-8").split("\n")
    if words and words[-1] == "":
        words.pop()
    raw = st_p.read_bytes()
    (n,) = np.frombuffer(raw[:8], dtype="<u8")
    header = json.loads(raw[8 : 8 + int(n)])
    meta = header["vectors"]
    if meta["dtype"] != "F16":
        raise ValueError(f"{st_p}: expected F16, got {meta['dtype']}")
    a, b = meta["data_offsets"]
    base = 8 + int(n)
    vec = np.frombuffer(raw[base + a : base + b], dtype="<f2").reshape(meta["shape"])
    if vec.shape[0] != len(words):
        raise ValueError(f"{st_p}: {vec.shape[0]} rows but {len(words)} words in {vocab_p}")
    return {w: i for i, w in enumerate(words)}, vec.astype(np.float64)


def load_grounded(paths: list[Path]) -> dict[str, dict]:
    rows: dict[str, dict] = {}
    for p in paths:
        if not p.is_file():
            raise FileNotFoundError(f"grounded features file not found: {p}")
        cols = None
        for line in p.read_text(encoding="utf-8").splitlines():
            if line.startswith("#"):
                continue
            t = line.split("\t")
            if cols is None:
                cols = t
                continue
            r = dict(zip(cols, t))
            lab = None
            if r["color_L"]:
                lab = (float(r["color_L"]), float(r["color_a"]), float(r["color_b"]))
            rows[r["word"]] = {
                "lab": lab,
                "size": int(r["size"]) if r["size"] else 0,
                "shape": r["shape"],
                "degree": r["degree"],
                "file": p.name,
            }
    return rows


def read_bowl_rgb(path: Path) -> dict[str, tuple[int, int, int]]:
    if not path.is_file():
        raise FileNotFoundError(f"simulator kinds source not found: {path}")
    src = path.read_text(encoding="utf-8")
    m = re.search(r"pub fn rgb\(self\) -> \[u8; 3\] \{(.*?)\n    \}", src, re.S)
    if not m:
        raise ValueError(f"{path}: cannot find `pub fn rgb`")
    out = {
        k.lower(): (int(r), int(g), int(b))
        for k, r, g, b in re.findall(r"Color::(\w+) => \[(\d+), (\d+), (\d+)\]", m.group(1))
    }
    if len(out) != 5:
        raise ValueError(f"{path}: expected 5 colours in `rgb`, found {sorted(out)}")
    return out


# ------------------------------------------------------------------------------ colour


def srgb_to_lab(rgb):
    def lin(c8):
        c = c8 / 255.0
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (lin(c) for c in rgb)
    x = 0.4124564 * r + 0.3575761 * g + 0.1804375 * b
    y = 0.2126729 * r + 0.7151522 * g + 0.0721750 * b
    z = 0.0193339 * r + 0.1191920 * g + 0.9503041 * b
    d = 6.0 / 29.0

    def f(t):
        return t ** (1.0 / 3.0) if t > d**3 else t / (3.0 * d * d) + 4.0 / 29.0

    fx, fy, fz = f(x / 0.95047), f(y / 1.0), f(z / 1.08883)
    return (116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz))


def ciede2000(lab1, lab2) -> float:
    """CIEDE2000 colour difference (Sharma, Wu, Dalal 2005), kL = kC = kH = 1."""
    L1, a1, b1 = lab1
    L2, a2, b2 = lab2
    cbar = (math.hypot(a1, b1) + math.hypot(a2, b2)) / 2
    g = 0.5 * (1 - math.sqrt(cbar**7 / (cbar**7 + 25.0**7)))
    a1p, a2p = (1 + g) * a1, (1 + g) * a2
    c1p, c2p = math.hypot(a1p, b1), math.hypot(a2p, b2)
    h1p = math.degrees(math.atan2(b1, a1p)) % 360 if c1p else 0.0
    h2p = math.degrees(math.atan2(b2, a2p)) % 360 if c2p else 0.0
    dlp, dcp = L2 - L1, c2p - c1p
    if c1p * c2p == 0:
        dhp = 0.0
    else:
        dhp = h2p - h1p
        if dhp > 180:
            dhp -= 360
        elif dhp < -180:
            dhp += 360
    dHp = 2 * math.sqrt(c1p * c2p) * math.sin(math.radians(dhp / 2))
    lbar, cbarp = (L1 + L2) / 2, (c1p + c2p) / 2
    if c1p * c2p == 0:
        hbar = h1p + h2p
    elif abs(h1p - h2p) <= 180:
        hbar = (h1p + h2p) / 2
    elif h1p + h2p < 360:
        hbar = (h1p + h2p + 360) / 2
    else:
        hbar = (h1p + h2p - 360) / 2
    t = (
        1
        - 0.17 * math.cos(math.radians(hbar - 30))
        + 0.24 * math.cos(math.radians(2 * hbar))
        + 0.32 * math.cos(math.radians(3 * hbar + 6))
        - 0.20 * math.cos(math.radians(4 * hbar - 63))
    )
    dtheta = 30 * math.exp(-(((hbar - 275) / 25) ** 2))
    rc = 2 * math.sqrt(cbarp**7 / (cbarp**7 + 25.0**7))
    sl = 1 + 0.015 * (lbar - 50) ** 2 / math.sqrt(20 + (lbar - 50) ** 2)
    sc = 1 + 0.045 * cbarp
    sh = 1 + 0.015 * cbarp * t
    rt = -math.sin(math.radians(2 * dtheta)) * rc
    return math.sqrt(
        (dlp / sl) ** 2 + (dcp / sc) ** 2 + (dHp / sh) ** 2 + rt * (dcp / sc) * (dHp / sh)
    )


# Sharma et al. 2005, Table 1, pairs 1, 7 and 17.
assert abs(ciede2000((50, 2.6772, -79.7751), (50, 0, -82.7485)) - 2.0425) < 1e-4
assert abs(ciede2000((50, 0, 0), (50, -1, 2)) - 2.3669) < 1e-4
assert abs(ciede2000((50, 2.5, 0), (73, 25, -18)) - 27.1492) < 1e-4


# ----------------------------------------------------------------------------- vectors


class Space:
    def __init__(self, glove_idx, glove_vec, grounded, bowl_lab):
        self.idx, self.vec, self.g, self.bowl = glove_idx, glove_vec, grounded, bowl_lab
        self.bowl_names = list(bowl_lab)

    def bowl_sims(self, lab):
        if lab is None:
            return [0.0] * 5
        return [math.exp(-((ciede2000(lab, self.bowl[k]) / SIGMA) ** 2) / 2) for k in self.bowl_names]

    def grounded(self, w: str, layout: str) -> list[float]:
        r = self.g.get(w)
        lab = r["lab"] if r else None
        size = float(r["size"]) if r else 0.0
        rnd = 1.0 if r and r["shape"] == "round" else 0.0
        sq = 1.0 if r and r["shape"] == "square" else 0.0
        isc = 1.0 if lab else 0.0
        L, a, b = lab if lab else (0.0, 0.0, 0.0)
        tail = [size, rnd, sq]
        if layout == "lab":
            return [isc, L / 100, a / 100, b / 100, *tail]
        if layout == "hue":
            c = math.hypot(a, b)
            h = math.atan2(b, a)
            return [isc, L / 100, c / 100, math.cos(h) * isc, math.sin(h) * isc, *tail]
        if layout == "bowl":
            return [isc, *self.bowl_sims(lab), *tail]
        if layout == "lab+bowl":
            return [isc, L / 100, a / 100, b / 100, *tail, *self.bowl_sims(lab)]
        raise ValueError(layout)

    def vector(self, w: str, layout: str | None, scale: float, glove: bool) -> np.ndarray:
        parts = []
        if glove:
            parts.append(self.vec[self.idx[w]] if w in self.idx else np.zeros(self.vec.shape[1]))
        if layout:
            parts.append(scale * np.asarray(self.grounded(w, layout)))
        return np.concatenate(parts)


def classify(space, train: dict[str, list[str]], tests: list[tuple[str, str]], layout, scale, glove):
    """Nearest centroid; returns {word: (pred_cos, pred_euc)} for the tests."""
    classes = list(train)
    tr = {c: np.stack([space.vector(w, layout, scale, glove) for w in ws]) for c, ws in train.items()}
    # centre = mean of the class centroids (class-balanced, so a word whose grounded part
    # is zero is not pushed towards the class with fewer training words)
    raw = np.stack([tr[c].mean(axis=0) for c in classes])
    mean = raw.mean(axis=0)
    cent = raw - mean
    cn = cent / np.maximum(np.linalg.norm(cent, axis=1, keepdims=True), 1e-12)
    out = {}
    for w, _ in tests:
        v = space.vector(w, layout, scale, glove) - mean
        cos = cn @ (v / max(np.linalg.norm(v), 1e-12))
        euc = np.linalg.norm(cent - v, axis=1)
        out[w] = (classes[int(np.argmax(cos))], classes[int(np.argmin(euc))])
    return out


# -------------------------------------------------------------------------------- main


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--glove-dir", type=Path, default=Path("assets/glove"))
    p.add_argument("--grounded", type=Path, default=Path("assets/lexicon/grounded.tsv"))
    p.add_argument("--grounded-oov", type=Path, default=Path("assets/lexicon/grounded_oov.tsv"))
    p.add_argument("--instruct", type=Path, default=Path("crates/mpn-data/src/instruct/words.rs"))
    p.add_argument("--kinds", type=Path, default=Path("crates/mpn-sim/src/kinds.rs"))
    p.add_argument("--out", type=Path, default=None, help="also write the report here")
    args = p.parse_args(argv)
    try:
        idx, vec = load_glove(args.glove_dir)
        g = load_grounded([args.grounded, args.grounded_oov])
        lists = read_instruct(args.instruct)
        bowl_rgb = read_bowl_rgb(args.kinds)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    bowl_lab = {k: srgb_to_lab(v) for k, v in bowl_rgb.items()}
    space = Space(idx, vec, g, bowl_lab)
    lines: list[str] = []

    def say(s=""):
        lines.append(s)

    train = {f: {} for f in ("color", "size", "shape")}
    held = {f: [] for f in ("color", "size", "shape")}
    for f in lists.features:
        train[f.feature][f.value] = list(f.train)
        held[f.feature] += [(w, f.value) for w in f.held_out]
    seen = {w for f in lists.features for w in f.train}

    # -- test sets with their classes (by rule)
    def color_rule(w):
        r = g.get(w)
        if not r or not r["lab"]:
            return None, "no colour in the lexicon"
        d = sorted((ciede2000(r["lab"], bowl_lab[k]), k) for k in bowl_lab)
        why = f"dE00 {d[0][1]} {d[0][0]:.1f}, {d[1][1]} {d[1][0]:.1f}"
        if d[1][0] < MARGIN * d[0][0]:
            return None, why + " (ambiguous)"
        return d[0][1], why

    tests: dict[str, dict[str, list[tuple[str, str]]]] = {}
    notes: dict[str, str] = {}
    unscored: list[str] = []

    def add(group, feat, w, cls, why):
        if w in seen:
            raise SystemExit(f"test word {w!r} is a training word")
        tests.setdefault(group, {}).setdefault(feat, []).append((w, cls))
        notes[w] = why

    for feat in ("color", "size", "shape"):
        for w, gen_cls in held[feat]:
            why = "generator's held-out list"
            if feat == "color":
                cls, rule = color_rule(w)
                why += f"; colour rule: {cls or '-'} ({rule})"
            add("held-out", feat, w, gen_cls, why)
    for w in COLOR_TEST:
        cls, why = color_rule(w)
        if cls is None:
            unscored.append(f"{w}: {why}")
        else:
            add("in GloVe", "color", w, cls, why)
    for w in COLOR_AMBIGUOUS:
        cls, why = color_rule(w)
        unscored.append(f"{w}: ambiguous to a person; rule: {cls or '-'} ({why})")
    for w in COLOR_OOV_TEST:
        cls, why = color_rule(w)
        if cls is None:
            unscored.append(f"{w} (OOV): {why}")
        else:
            add("OOV (zero GloVe)", "color", w, cls, why)
    for feat, words, oov in (
        ("size", SIZE_TEST, SIZE_OOV_TEST),
        ("shape", SHAPE_TEST, SHAPE_OOV_TEST),
    ):
        for group, ws in (("in GloVe", words), ("OOV (zero GloVe)", oov)):
            for w in ws:
                r = g.get(w)
                v = r and (r["size"] if feat == "size" else r["shape"])
                if not v:
                    unscored.append(f"{w}: the lexicon has no {feat}")
                    continue
                cls = ("large" if v > 0 else "small") if feat == "size" else v
                add(group, feat, w, cls, f"lexicon ({r['degree'] or 'shape'})")
    for w, (feat, cls, why) in HAND_TEST.items():
        if w in g:
            raise SystemExit(f"hand-labelled {w!r} is in the lexicon; move it")
        add("outside lexicon (by hand)", feat, w, cls, why)

    for group in tests:
        for feat in tests[group]:
            for w, _ in tests[group][feat]:
                if group in ("held-out", "in GloVe") and w not in idx:
                    raise SystemExit(f"{w} is not in the GloVe subset")

    # -- configurations
    configs = [("GloVe only", None, 0.0, True)]
    for layout in ("lab", "hue", "bowl", "lab+bowl"):
        for s in (1.0, 2.0, 4.0, 8.0):
            configs.append((f"GloVe+{layout} x{s:g}", layout, s, True))
    for layout in ("lab", "bowl"):
        configs.append((f"{layout} only", layout, 1.0, False))

    groups = list(tests)
    results = {}
    for name, layout, s, glove in configs:
        res = {}
        for group in groups:
            for feat, tl in tests[group].items():
                pred = classify(space, train[feat], tl, layout, s, glove)
                res[(group, feat)] = [(w, c, *pred[w]) for w, c in tl]
        results[name] = res

    # -- report
    say("# mpn grounded lexicon: nearest-centroid proxy (scripts/lexicon/proxy.py)")
    say(f"# training synonyms per class, from {args.instruct.as_posix()}:")
    for feat in train:
        say("#   " + "; ".join(f"{c}: {' '.join(ws)}" for c, ws in train[feat].items()))
    say("# bowl colours (sim sRGB -> Lab): " + ", ".join(
        f"{k} {bowl_rgb[k]} ({', '.join(f'{x:.1f}' for x in v)})" for k, v in bowl_lab.items()))
    say("# metric: accuracy of nearest centroid, cosine on per-feature mean-centred vectors"
        " (Euclidean in brackets)")
    say("# caveat: the colour classes of non-held-out words come from CIEDE2000 to the bowl colours,"
        " the same distance the 'bowl' layouts encode,")
    say("# so 'bowl' rows are partly circular for those words; 'lab'/'hue' rows are not."
        " OOV/hand columns are meaningless for 'GloVe only' (zero vectors).")
    say()
    short = {"held-out": "HO", "in GloVe": "", "OOV (zero GloVe)": "oov-", "outside lexicon (by hand)": "hand-"}
    cols = [(group, feat) for group in groups for feat in tests[group]]
    say("columns: HO = the generator's held-out words (class from instruct.rs); colour/size/shape ="
        " other words in GloVe (class by rule); oov-* = lexicon words GloVe lacks, zero GloVe part;"
        " hand-* = words the lexicon is silent about, class by hand; 'in GloVe' = HO + colour + size + shape")
    norms = np.mean([np.linalg.norm(vec[idx[w]]) for f in lists.features for w in f.train if w in idx])
    say(f"mean |GloVe| of the training feature words: {norms:.2f}; grounded part norm x scale: "
        + ", ".join(
            f"{lay} {np.mean([np.linalg.norm(space.grounded(w, lay)) for f in lists.features for w in f.train]):.2f}"
            for lay in ("lab", "hue", "bowl", "lab+bowl")))
    say()
    head = f"{'configuration':22s}"
    for group, feat in cols:
        name = short[group] + ({"color": "colour"}.get(feat, feat) if group != "held-out" else feat[:2])
        head += f" | {name + ' (' + str(len(tests[group][feat])) + ')':>14s}"
    say(head + f" | {'in GloVe':>14s}")
    for name, _, _, _ in configs:
        res = results[name]
        line = f"{name:22s}"
        tot_c = tot_e = tot_n = 0
        for group, feat in cols:
            rows = res[(group, feat)]
            c = sum(r[1] == r[2] for r in rows)
            e = sum(r[1] == r[3] for r in rows)
            line += f" | {f'{c}/{len(rows)} [{e}]':>14s}"
            if group in ("held-out", "in GloVe"):
                tot_c, tot_e, tot_n = tot_c + c, tot_e + e, tot_n + len(rows)
        line += f" | {f'{tot_c}/{tot_n} [{tot_e}]':>14s}"
        say(line)
    say()

    def show(name):
        say(f"## per-word: {name} (word: rule class -> cosine / euclidean prediction; * = miss)")
        for group in groups:
            for feat in tests[group]:
                parts = []
                for w, c, pc, pe in results[name][(group, feat)]:
                    mark = "" if pc == c else "*"
                    parts.append(f"{w}:{c}->{pc}/{pe}{mark}")
                say(f"[{group}] {feat}: " + ", ".join(parts))
        say()

    show("GloVe only")
    for name in ("GloVe+lab x4", "GloVe+hue x4", "GloVe+lab x8", "GloVe+bowl x4", "GloVe+lab+bowl x4"):
        show(name)
    say("## test classes by rule")
    for group in groups:
        for feat in tests[group]:
            say(f"[{group}] {feat}: " + "; ".join(f"{w} {c} ({notes[w]})" for w, c in tests[group][feat]))
    say()
    say("## typos (one edit) and whether the typo is itself a GloVe-subset word")
    say("# a typo that is a word (hug, mall, ground, blur, ...) cannot be told from a real word by a")
    say("# vocabulary lookup; only an out-of-vocabulary typo is a candidate for spelling correction")
    for typo, good, kind in TYPOS:
        rank = idx.get(typo)
        say(f"{typo:14s} for {good:14s} ({kind:13s}): " + (f"IN vocab (row {rank})" if rank is not None else "not in vocab"))
    say("# per generator feature word: one-edit variants that are GloVe-subset words")
    for f in lists.features:
        parts = []
        for w in f.train + f.held_out:
            hits = sorted(edits1(w) & idx.keys(), key=lambda x: idx[x])
            parts.append(f"{w} {len(hits)}" + (f" ({' '.join(hits[:6])}{' ...' if len(hits) > 6 else ''})" if hits else ""))
        say(f"{f.feature} {f.value}: " + "; ".join(parts))
    say()
    say("## not scored")
    for u in unscored:
        say(f"- {u}")
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
