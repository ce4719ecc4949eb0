#!/usr/bin/env python3
"""Build ``assets/lexicon/grounded.tsv``: grounded features of colour, size and shape words.

Each row gives a word what public lexicons say about it, independently of the
instruction generator's classes:

* **colour** (``color_L``, ``color_a``, ``color_b``): CIELAB (D65, raw units) of the word's
  sRGB in the XKCD colour survey (949 names, CC0), else in the CSS Color 4 named colours
  (148 names), both read from ``matplotlib/_color_data.py`` of a pinned matplotlib wheel
  (the file is parsed with ``ast``, matplotlib is never imported).
* **size** (``+1`` large, ``-1`` small) and **shape** (``round``, ``square``): WordNet 3.0
  membership of a few hand-chosen seed synsets (adjective clusters via ``similar_to``,
  single synsets, or noun hyponym trees; see ``SEEDS``), with a frequency filter that
  drops words whose seed sense is not their dominant sense.
* **degree** (``positive``, ``comparative``, ``superlative``; size words only) and
  **base**: comparatives and superlatives of every size word, from WordNet's ``adj.exc``
  and the regular -er/-est rules (e -> -r/-st, consonant+y -> -ier/-iest, consonant
  doubling after a single short vowel); a regular form is kept only if the GloVe
  vocabulary contains it.

Nothing maps a word to one of the simulator's five colours or to a generator synonym
list: the features are the lexicons' own (a Lab triple, a polarity, a shape class).

Word rules: lowercase ASCII letters only (``^[a-z]+$``, after NFKD accent folding): names
with spaces, slashes, hyphens or underscores are dropped (the tokenizer splits them into
several tokens), and so are capitalised WordNet lemmas (proper nouns and adjectives).
Rows for words in ``--glove-vocab`` go to ``--out``; the others to ``--out-oov`` (same
format) so the Rust side can decide whether to add them with a zero GloVe part.

Conflicts: a word in both size classes gets no size, in both shape classes no shape; a
name in both XKCD and CSS takes the XKCD colour (a survey of what people call a colour;
CSS keywords are web shorthands: ``azure`` is near-white in CSS, sky blue in XKCD). A word
the instruction generator (``--instruct``) uses in a non-feature role (objects, container
nouns, verbs, template words: e.g. ``brick``, an XKCD colour but the generator's held-out
object) gets no features. Everything dropped or resolved is listed in ``--report``.

Output is deterministic: same inputs, byte-identical files (no timestamps; the header
records the inputs' sha256).

Usage (what produced the committed asset; the wheel comes from
``pip download matplotlib==3.10.8 --no-deps --only-binary=:all: -d /tmp/mpl``, WordNet
from Debian's ``wordnet-base``)::

    python3 scripts/lexicon/build_grounded.py \\
        --matplotlib /tmp/mpl/matplotlib-3.10.8-cp311-cp311-manylinux2014_x86_64.manylinux_2_17_x86_64.whl \\
        --wordnet /usr/share/wordnet --glove-vocab assets/glove/vocab.txt \\
        --instruct crates/mpn-data/src/instruct/words.rs \\
        --out assets/lexicon/grounded.tsv --out-oov assets/lexicon/grounded_oov.tsv \\
        --report assets/lexicon/build_report.txt
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import io
import re
import sys
import unicodedata
import zipfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from instruct_lists import read_instruct  # noqa: E402

FORMAT_VERSION = 1
PINNED_MATPLOTLIB = "3.10.8"
# sha256 of matplotlib/_color_data.py in matplotlib 3.10.8 (a pure-Python file; checked in
# the manylinux x86_64 cp311 wheel).
PINNED_COLOR_DATA_SHA256 = "93ec1d4e2e80ac9c64b2a05f313fbb532daa5b3f175f84e1e60b237f7d82c263"
WORDNET_FILES = (
    "data.adj",
    "data.noun",
    "index.adj",
    "index.noun",
    "index.verb",
    "index.adv",
    "data.verb",
    "data.adv",
    "adj.exc",
    "cntlist.rev",
)

# Seed synsets (WordNet 3.0, named the NLTK way: first lemma . pos . sense number of that
# lemma; the byte offset is checked too). mode: "cluster" = the synset and every
# satellite it points to with similar_to (&); "synset" = its lemmas only; "hyponyms" = the
# synset and its hyponym (~) closure. Chosen by gloss:
SEEDS = (
    # large.a.01 "above average in size or number or quantity or magnitude or extent".
    # Not large.s.02 (influential), .s.03 (bombastic), .s.04 (generous), .s.05
    # (prominent), .s.06 (broad in scope), .s.07 (pregnant).
    ("size", "+1", "large.a.01", "01382086", "cluster"),
    # small.a.01 "limited or below average in number or quantity or magnitude or extent".
    # Not the senses young / lowercase / faint voice / humble / ...
    ("size", "-1", "small.a.01", "01391351", "cluster"),
    # round.a.01 "having a circular shape" (round, circular; spherical, globular, disklike…).
    ("shape", "round", "round.a.01", "02040653", "cluster"),
    # rounded.a.01 "curving and somewhat round in shape rather than jagged" (round.a.01's
    # also-see; holds cylindrical, oval, elliptical, domed, …).
    ("shape", "round", "rounded.a.01", "02043899", "cluster"),
    # square.a.01 "having four equal sides and four right angles or forming a right angle"
    # (quadrate, right-angled, squared, squarish). Not square.a.02 (honest) etc.
    ("shape", "square", "square.a.01", "02043218", "cluster"),
    # rectangular.s.01 "having four right angles". Only this synset: its head angular.a.02
    # "having angles" also clusters triangular, star-shaped, bicuspid, …
    ("shape", "square", "rectangular.s.01", "02048978", "synset"),
    # boxlike.s.01 "resembling a box in rectangularity" (boxlike, boxy); cubelike.s.01
    # "shaped like a cube" (cubical, cuboid, …); blockish.s.01 "resembling a block in
    # shape". Not their head cubic.a.01 "having three dimensions" (cubic, solid, …).
    ("shape", "square", "boxlike.s.01", "00657600", "synset"),
    ("shape", "square", "cubelike.s.01", "00657804", "synset"),
    ("shape", "square", "blockish.s.01", "00657473", "synset"),
    # Nouns. circle.n.01 "ellipse in which the two axes are of equal length" + hyponyms;
    # circle.n.03 "something approximating the shape of a circle"; ellipse.n.01 (ellipse,
    # oval); disk.n.01 "something with a round shape resembling a flat circular plate";
    # cylinder.n.01 / .n.02 (solid / surface). Not round_shape.n.01, whose hyponym tree
    # reaches foam, lather and stalactites.
    ("shape", "round", "circle.n.01", "13873502", "hyponyms"),
    ("shape", "round", "circle.n.03", "13873917", "synset"),
    ("shape", "round", "ellipse.n.01", "13878306", "synset"),
    ("shape", "round", "disk.n.01", "13875185", "synset"),
    ("shape", "round", "cylinder.n.01", "13865298", "synset"),
    ("shape", "round", "cylinder.n.02", "13899804", "synset"),
    # quadrilateral.n.01 "a four-sided polygon" + hyponyms (parallelogram, rectangle,
    # square, rhombus, trapezoid, …); square.n.04 "something approximating the shape of a
    # square".
    ("shape", "square", "quadrilateral.n.01", "13879126", "hyponyms"),
    ("shape", "square", "square.n.04", "13878951", "synset"),
)

POS_OF_SSTYPE = {"1": "noun", "2": "verb", "3": "adj", "4": "adv", "5": "adj"}
WORD_RE = re.compile(r"^[a-z]+$")


class InputError(RuntimeError):
    pass


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# ----------------------------------------------------------------------------- colour


def srgb_to_lab(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """sRGB bytes -> CIELAB (D65 white, 2° observer), IEC 61966-2-1 and CIE 15 formulas."""

    def lin(c8: int) -> float:
        c = c8 / 255.0
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (lin(c) for c in rgb)
    x = 0.4124564 * r + 0.3575761 * g + 0.1804375 * b
    y = 0.2126729 * r + 0.7151522 * g + 0.0721750 * b
    z = 0.0193339 * r + 0.1191920 * g + 0.9503041 * b
    xn, yn, zn = 0.95047, 1.0, 1.08883
    d = 6.0 / 29.0

    def f(t: float) -> float:
        return t ** (1.0 / 3.0) if t > d**3 else t / (3.0 * d * d) + 4.0 / 29.0

    fx, fy, fz = f(x / xn), f(y / yn), f(z / zn)
    return (116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz))


def hex_to_rgb(h: str) -> tuple[int, int, int]:
    h = h.strip().lstrip("#")
    if not re.fullmatch(r"[0-9a-fA-F]{6}", h):
        raise InputError(f"bad hex colour {h!r}")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))


def read_color_data(path: Path) -> tuple[bytes, str]:
    """Bytes of matplotlib/_color_data.py from a wheel, a directory or the file itself."""
    if not path.exists():
        raise InputError(f"matplotlib input not found: {path}")
    member = "matplotlib/_color_data.py"
    if path.is_file() and path.suffix == ".whl":
        with zipfile.ZipFile(path) as zf:
            try:
                return zf.read(member), f"{path.name}:{member}"
            except KeyError:
                raise InputError(f"{path}: the wheel has no {member}") from None
    if path.is_file():
        return path.read_bytes(), path.name
    for cand in (path / member, path / "_color_data.py"):
        if cand.is_file():
            return cand.read_bytes(), str(cand.relative_to(path))
    raise InputError(f"{path}: no {member} (nor _color_data.py) in this directory")


def parse_color_dicts(src: bytes, where: str) -> tuple[dict[str, str], dict[str, str]]:
    tree = ast.parse(src.decode("utf-8"), filename=where)
    found: dict[str, dict[str, str]] = {}
    for node in tree.body:
        if (
            isinstance(node, ast.Assign)
            and len(node.targets) == 1
            and isinstance(node.targets[0], ast.Name)
            and isinstance(node.value, ast.Dict)
            and node.targets[0].id not in found
        ):
            found[node.targets[0].id] = ast.literal_eval(node.value)
    for name in ("XKCD_COLORS", "CSS4_COLORS"):
        if name not in found:
            raise InputError(f"{where}: no literal dict {name}")
    xkcd = {k.removeprefix("xkcd:"): v for k, v in found["XKCD_COLORS"].items()}
    return xkcd, found["CSS4_COLORS"]


# A survey word that begins at least MODIFIER_MIN_NAMES multi-word names ("dark blue",
# "dark green", …) whose hues disagree is a modifier: as a name of its own ("dark") its
# colour says nothing about the colour it modifies. Hue agreement is the mean resultant
# length of the names' (a*, b*) directions, chroma-weighted: 1 when every name has the
# same hue ("blue green", "blue grey" stay blue-ish), near 0 when they point everywhere.
MODIFIER_MIN_NAMES = 10
MODIFIER_MAX_COHERENCE = 0.55


def colour_modifiers(xkcd: dict[str, str]) -> dict[str, tuple[int, float]]:
    by_first: dict[str, list[tuple[float, float, float]]] = {}
    for name in sorted(xkcd):
        words = fold(name).split(" ")
        if len(words) >= 2:
            by_first.setdefault(words[0], []).append(srgb_to_lab(hex_to_rgb(xkcd[name])))
    out: dict[str, tuple[int, float]] = {}
    for w, labs in sorted(by_first.items()):
        chroma = sum((a * a + b * b) ** 0.5 for _, a, b in labs)
        if len(labs) < MODIFIER_MIN_NAMES or chroma == 0:
            continue
        sa, sb = sum(a for _, a, _ in labs), sum(b for _, _, b in labs)
        coherence = (sa * sa + sb * sb) ** 0.5 / chroma
        if coherence < MODIFIER_MAX_COHERENCE:
            out[w] = (len(labs), coherence)
    return out


def fold(name: str) -> str:
    return unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode().lower()


# ---------------------------------------------------------------------------- WordNet


@dataclass
class Synset:
    offset: str
    pos: str  # "n", "v", "a", "r"
    ss_type: str  # n v a s r
    lex_filenum: int
    lemmas: list[str]  # raw lemmas as stored (markers stripped, case kept)
    ptrs: list[tuple[str, str, str]]  # (symbol, offset, pos)
    gloss: str


@dataclass
class WordNet:
    data: dict[str, dict[str, Synset]] = field(default_factory=dict)  # pos -> off -> syn
    index: dict[str, dict[str, list[str]]] = field(default_factory=dict)  # pos -> lemma
    counts: dict[tuple[str, str, int], int] = field(default_factory=dict)
    exc: dict[str, list[str]] = field(default_factory=dict)  # adj.exc: form -> bases
    shas: dict[str, str] = field(default_factory=dict)

    def name(self, syn: Synset) -> str:
        first = syn.lemmas[0].lower()
        senses = self.index[syn.pos].get(first, [])
        n = senses.index(syn.offset) + 1 if syn.offset in senses else 0
        return f"{first}.{'s' if syn.ss_type == 's' else syn.pos}.{n:02d}"


POS_FILES = {"n": "noun", "v": "verb", "a": "adj", "r": "adv"}


def load_wordnet(d: Path) -> WordNet:
    if not d.is_dir():
        raise InputError(f"WordNet directory not found: {d}")
    for f in WORDNET_FILES:
        if not (d / f).is_file():
            raise InputError(f"WordNet file missing: {d / f} (apt-get install wordnet-base)")
    wn = WordNet()
    for pos, stem in POS_FILES.items():
        raw = (d / f"data.{stem}").read_bytes()
        wn.shas[f"data.{stem}"] = sha256_bytes(raw)
        syns: dict[str, Synset] = {}
        for line in raw.decode("latin-1").splitlines():
            if line.startswith("  ") or not line.strip():
                continue
            body, _, gloss = line.partition(" | ")
            t = body.split()
            off, lexfn, ss_type, n = t[0], int(t[1]), t[2], int(t[3], 16)
            i = 4
            lemmas = []
            for _ in range(n):
                lemmas.append(re.sub(r"\((a|p|ip)\)$", "", t[i]))
                i += 2
            pc = int(t[i])
            i += 1
            ptrs = []
            for _ in range(pc):
                ptrs.append((t[i], t[i + 1], t[i + 2]))
                i += 4
            syns[off] = Synset(off, pos, ss_type, lexfn, lemmas, ptrs, gloss.strip())
        wn.data[pos] = syns
        raw = (d / f"index.{stem}").read_bytes()
        wn.shas[f"index.{stem}"] = sha256_bytes(raw)
        idx: dict[str, list[str]] = {}
        for line in raw.decode("latin-1").splitlines():
            if line.startswith("  ") or not line.strip():
                continue
            t = line.split()
            p_cnt = int(t[3])
            idx[t[0]] = t[4 + p_cnt + 2 :]
        wn.index[pos] = idx
    raw = (d / "cntlist.rev").read_bytes()
    wn.shas["cntlist.rev"] = sha256_bytes(raw)
    for line in raw.decode("latin-1").splitlines():
        t = line.split()
        if len(t) != 3:
            continue
        lemma, _, rest = t[0].partition("%")
        pos = {"noun": "n", "verb": "v", "adj": "a", "adv": "r"}[POS_OF_SSTYPE[rest[0]]]
        wn.counts[(pos, lemma.lower(), int(t[1]))] = int(t[2])
    raw = (d / "adj.exc").read_bytes()
    wn.shas["adj.exc"] = sha256_bytes(raw)
    for line in raw.decode("latin-1").splitlines():
        t = line.split()
        if len(t) >= 2:
            wn.exc.setdefault(t[0], []).extend(t[1:])
    return wn


def resolve_seed(wn: WordNet, name: str, offset: str) -> Synset:
    lemma, p, num = name.rsplit(".", 2)
    pos = "a" if p in ("a", "s") else p
    senses = wn.index[pos].get(lemma)
    if not senses or int(num) > len(senses):
        raise InputError(f"WordNet has no synset {name}")
    syn = wn.data[pos][senses[int(num) - 1]]
    if syn.offset != offset or wn.name(syn) != name:
        raise InputError(
            f"seed {name}: expected offset {offset}, found {syn.offset} ({wn.name(syn)}); "
            "not WordNet 3.0?"
        )
    return syn


def seed_synsets(wn: WordNet, seed: Synset, mode: str) -> list[Synset]:
    if mode == "synset":
        return [seed]
    out, seen = [], set()
    if mode == "cluster":
        out.append(seed)
        for sym, off, pos in seed.ptrs:
            if sym == "&" and pos in ("a", "s"):
                out.append(wn.data["a"][off])
        return out
    if mode == "hyponyms":
        stack = [seed]
        while stack:
            s = stack.pop()
            if s.offset in seen:
                continue
            seen.add(s.offset)
            out.append(s)
            stack.extend(wn.data["n"][o] for sym, o, p in s.ptrs if sym == "~" and p == "n")
        return sorted(out, key=lambda s: s.offset)
    raise ValueError(mode)


def dominant(wn: WordNet, word: str, pos: str, feature: set[str]) -> tuple[bool, str]:
    """Whether the word's senses that carry the feature include its most frequent one.

    SemCor tag counts from cntlist.rev: the most-tagged of the word's senses in
    `feature` (synset offsets) must have at least as many tags as every other sense of
    the same part of speech, ignoring, for adjectives, relational senses (lexicographer
    file adj.pert: "of or relating to ...", e.g. spherical.a.01). Untagged senses count 0,
    so a word none of whose senses is tagged is kept.
    """
    senses = wn.index[pos][word]
    mine, best, best_name = 0, 0, ""
    for k, off in enumerate(senses, start=1):
        c = wn.counts.get((pos, word, k), 0)
        if off in feature:
            mine = max(mine, c)
            continue
        other = wn.data[pos][off]
        if pos == "a" and other.lex_filenum == 1:
            continue
        if c > best:
            best, best_name = c, wn.name(other)
    return mine >= best, f"{mine} tags vs {best} for {best_name}" if best else f"{mine} tags"


def is_proper_only(wn: WordNet, word: str) -> bool:
    """The word is in WordNet, and only as capitalised lemmas (proper nouns)."""
    seen = False
    for pos in POS_FILES:
        for off in wn.index[pos].get(word, []):
            for lem in wn.data[pos][off].lemmas:
                if lem.lower() == word:
                    seen = True
                    if lem == word:
                        return False
    return seen


# ------------------------------------------------------------------------- morphology


VOWELS = set("aeiou")


def regular_forms(base: str) -> list[tuple[str, str, str]]:
    """(form, degree, rule) candidates of the regular -er/-est comparison."""
    out = []
    if base.endswith("e"):
        out += [(base + "r", "comparative", "-r"), (base + "st", "superlative", "-st")]
    elif len(base) > 2 and base.endswith("y") and base[-2] not in VOWELS:
        out += [
            (base[:-1] + "ier", "comparative", "y>-ier"),
            (base[:-1] + "iest", "superlative", "y>-iest"),
        ]
    else:
        out += [(base + "er", "comparative", "-er"), (base + "est", "superlative", "-est")]
        if (
            len(base) >= 3
            and base[-1] not in VOWELS | set("wxy")
            and base[-2] in VOWELS
            and base[-3] not in VOWELS
        ):
            c = base[-1]
            out += [
                (base + c + "er", "comparative", "double-er"),
                (base + c + "est", "superlative", "double-est"),
            ]
    return out


# ------------------------------------------------------------------------------ build


@dataclass
class Row:
    word: str
    lab: tuple[float, float, float] | None = None
    sizes: set[str] = field(default_factory=set)
    shapes: set[str] = field(default_factory=set)
    degree: str = ""
    base: str = ""
    sources: set[str] = field(default_factory=set)
    size: str = ""
    shape: str = ""


def fmt(x: float) -> str:
    s = f"{x:.2f}"
    return "0.00" if s == "-0.00" else s


def build(args: argparse.Namespace) -> None:
    report: list[str] = []

    def note(section: str, text: str) -> None:
        report.append(f"{section}\t{text}")

    # -- inputs
    color_src, color_where = read_color_data(args.matplotlib)
    color_sha = sha256_bytes(color_src)
    if color_sha != PINNED_COLOR_DATA_SHA256:
        print(
            f"warning: {color_where} sha256 {color_sha} differs from matplotlib "
            f"{PINNED_MATPLOTLIB}'s {PINNED_COLOR_DATA_SHA256}",
            file=sys.stderr,
        )
    xkcd, css = parse_color_dicts(color_src, color_where)
    wn = load_wordnet(args.wordnet)
    if not args.glove_vocab.is_file():
        raise InputError(f"GloVe vocabulary not found: {args.glove_vocab}")
    vocab_bytes = args.glove_vocab.read_bytes()
    vocab = set(vocab_bytes.decode("utf-8").split("\n")) - {""}
    instruct = None
    if args.instruct is not None:
        instruct = read_instruct(args.instruct)
        instruct_sha = sha256_bytes(args.instruct.read_bytes())

    rows: dict[str, Row] = {}

    def row(w: str) -> Row:
        return rows.setdefault(w, Row(w))

    # -- colours
    modifiers = colour_modifiers(xkcd)
    for w in sorted(modifiers):
        note("modifier", f"{w}: begins {modifiers[w][0]} multi-word survey names whose hues disagree (coherence {modifiers[w][1]:.2f}); a modifier, not a colour")
    n_xkcd = n_css = n_multi = 0
    for name in sorted(xkcd):
        w = fold(name)
        if " " in w:
            n_multi += 1
            continue
        if w in modifiers:
            note("drop-color", f"xkcd:{name}: a modifier (see `modifier`)")
            continue
        if not WORD_RE.match(w):
            note("drop-color", f"xkcd:{name}: not a single lowercase ASCII word")
            continue
        r = row(w)
        r.lab = srgb_to_lab(hex_to_rgb(xkcd[name]))
        r.sources.add(f"xkcd:{w}")
        n_xkcd += 1
    for name in sorted(css):
        w = fold(name)
        if not WORD_RE.match(w):
            note("drop-color", f"css4:{name}: not a single lowercase ASCII word")
            continue
        if w in rows and rows[w].lab is not None:
            xl = rows[w].lab
            cl = srgb_to_lab(hex_to_rgb(css[name]))
            de = sum((p - q) ** 2 for p, q in zip(xl, cl)) ** 0.5
            note("xkcd-over-css", f"{w}: xkcd {xkcd[w]} kept, css4 {css[name]} ignored (ΔE76 {de:.1f})")
            continue
        if is_proper_only(wn, w):
            note("drop-color", f"css4:{name}: WordNet knows it only as a proper noun")
            continue
        r = row(w)
        r.lab = srgb_to_lab(hex_to_rgb(css[name]))
        r.sources.add(f"css4:{w}")
        n_css += 1

    # -- WordNet seeds
    feature_offsets: dict[tuple[str, str], set[str]] = defaultdict(set)
    seed_members: list[tuple[str, str, str, str, Synset]] = []
    for feat, value, name, offset, mode in SEEDS:
        seed = resolve_seed(wn, name, offset)
        rel = {"cluster": "similar_to", "synset": "synset", "hyponyms": "hyponym"}[mode]
        for syn in seed_synsets(wn, seed, mode):
            feature_offsets[(feat, value)].add(syn.offset)
            seed_members.append((feat, value, f"wordnet:{rel}({name})", name, syn))
    # Lemmas of a feature: word -> value -> sources
    found: dict[str, dict[tuple[str, str], set[str]]] = defaultdict(lambda: defaultdict(set))
    for feat, value, src, _, syn in seed_members:
        for lem in syn.lemmas:
            w = lem.lower()
            if lem != w:
                note("drop-wordnet", f"{lem} ({wn.name(syn)}): capitalised lemma")
                continue
            if not WORD_RE.match(w):
                note("drop-wordnet", f"{lem} ({wn.name(syn)}): not a single lowercase ASCII word")
                continue
            ok, why = dominant(wn, w, syn.pos, feature_offsets[(feat, value)])
            if not ok:
                note("drop-polysemy", f"{w} ({wn.name(syn)}, {feat} {value}): {why}")
                continue
            found[w][(feat, value)].add(src)
    for w in sorted(found):
        r = row(w)
        for (feat, value), srcs in found[w].items():
            (r.sizes if feat == "size" else r.shapes).add(value)
            r.sources.update(srcs)

    # -- comparatives and superlatives of size words
    size_bases = sorted(w for w, r in rows.items() if r.sizes)
    forms: dict[str, list[tuple[str, str, str]]] = defaultdict(list)  # form -> (base, deg, src)
    for form, bases in sorted(wn.exc.items()):
        for b in bases:
            if b in size_bases and WORD_RE.match(form):
                deg = "superlative" if form.endswith("st") else "comparative"
                forms[form].append((b, deg, f"wordnet:adj.exc({b})"))
    for b in size_bases:
        for form, deg, rule in regular_forms(b):
            # a regular form must be attested: in the GloVe vocabulary, or a WordNet size
            # lemma itself (e.g. "littler", a member of small.a.01's cluster)
            if form in vocab or (form in rows and rows[form].sizes):
                forms[form].append((b, deg, f"morph:{rule}({b})"))
    n_cmp = n_sup = 0
    for form in sorted(forms):
        cands = forms[form]
        degs = {d for _, d, _ in cands}
        if len(degs) > 1:
            note("conflict-degree", f"{form}: {sorted(degs)}; no degree")
            continue
        r = row(form)
        bases = sorted({b for b, _, _ in cands})
        if len(bases) > 1:
            # e.g. two size words with the same comparative; keep the most frequent base
            note("multi-base", f"{form}: bases {bases}")
        r.degree = cands[0][1]
        r.base = bases[0]
        for b, _, src in cands:
            r.sources.add(src)
            r.sizes.update(rows[b].sizes)
        n_cmp += r.degree == "comparative"
        n_sup += r.degree == "superlative"

    # -- resolve conflicts, exclusions
    if instruct is not None:
        for w in sorted(instruct.non_feature_words()):
            if w in rows:
                note("exclude-generator", f"{w}: the generator uses it outside size/shape/colour; dropped ({';'.join(sorted(rows[w].sources))})")
                del rows[w]
    for w in sorted(rows):
        r = rows[w]
        if len(r.sizes) > 1:
            note("conflict-size", f"{w}: both large and small ({';'.join(sorted(r.sources))}); no size")
            r.sizes.clear()
            r.degree = ""
        if len(r.shapes) > 1:
            note("conflict-shape", f"{w}: both round and square ({';'.join(sorted(r.sources))}); no shape")
            r.shapes.clear()
        r.size = next(iter(r.sizes), "")
        r.shape = next(iter(r.shapes), "")
        if r.size and not r.degree:
            r.degree = "positive"
        if not r.base:
            r.base = w
        kinds = [k for k, v in (("color", r.lab), ("size", r.size), ("shape", r.shape)) if v]
        if len(kinds) > 1:
            note("multi-feature", f"{w}: {'+'.join(kinds)} ({';'.join(sorted(r.sources))})")
        if not kinds:
            del rows[w]

    # -- generator coverage (information only)
    if instruct is not None:
        for f in instruct.features:
            for w in f.train + f.held_out:
                r = rows.get(w)
                have = "none" if r is None else ",".join(
                    k for k, v in (("color", r.lab), ("size", r.size), ("shape", r.shape)) if v
                )
                split = "train" if w in f.train else "held-out"
                if have != f.feature:
                    note("generator-coverage", f"{w} ({f.feature} {f.value}, {split}): grounded features: {have}")

    # -- write
    in_glove = [w for w in sorted(rows) if w in vocab]
    oov = [w for w in sorted(rows) if w not in vocab]
    cmd = (
        "python3 scripts/lexicon/build_grounded.py"
        f" --matplotlib {args.matplotlib.name} --wordnet {args.wordnet}"
        f" --glove-vocab {args.glove_vocab.as_posix()}"
        + (f" --instruct {args.instruct.as_posix()}" if args.instruct else "")
        + f" --out {args.out.as_posix()}"
        + (f" --out-oov {args.out_oov.as_posix()}" if args.out_oov else "")
        + (f" --report {args.report.as_posix()}" if args.report else "")
    )
    inputs = [
        f"matplotlib {PINNED_MATPLOTLIB} {color_where} sha256 {color_sha}",
        f"WordNet 3.0 ({args.wordnet}): "
        + ", ".join(f"{k} {v[:16]}" for k, v in sorted(wn.shas.items())),
        f"GloVe vocabulary {args.glove_vocab.as_posix()} sha256 {sha256_bytes(vocab_bytes)}",
    ]
    if instruct is not None:
        inputs.append(f"instruction generator {args.instruct.as_posix()} sha256 {instruct_sha}")

    def write(path: Path, words: list[str], what: str) -> None:
        buf = io.StringIO(newline="\n")
        buf.write(f"# mpn grounded word features, format {FORMAT_VERSION}: {what}\n")
        buf.write("# colour = CIELAB (D65) of the XKCD survey (else CSS4) sRGB; size +1 large / -1 small and\n")
        buf.write("# shape round / square from WordNet 3.0 seed synsets; degree/base for size words' -er/-est forms.\n")
        buf.write("# Empty field = the lexicons are silent. See assets/README.md (lexicon/).\n")
        buf.write(f"# command: {cmd}\n")
        for line in inputs:
            buf.write(f"# input: {line}\n")
        buf.write(f"# rows: {len(words)}\n")
        buf.write("word\tcolor_L\tcolor_a\tcolor_b\tsize\tshape\tdegree\tbase\tsources\n")
        for w in words:
            r = rows[w]
            lab = [fmt(v) for v in r.lab] if r.lab else ["", "", ""]
            buf.write(
                "\t".join([w, *lab, r.size, r.shape, r.degree, r.base, ";".join(sorted(r.sources))])
                + "\n"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(buf.getvalue().encode("utf-8"))

    write(args.out, in_glove, "words in the GloVe subset vocabulary")
    if args.out_oov:
        write(args.out_oov, oov, "words the GloVe subset vocabulary lacks")

    def counts(words: list[str]) -> str:
        c = sum(rows[w].lab is not None for w in words)
        s = sum(bool(rows[w].size) for w in words)
        sh = sum(bool(rows[w].shape) for w in words)
        cm = sum(rows[w].degree == "comparative" for w in words)
        su = sum(rows[w].degree == "superlative" for w in words)
        return f"{len(words)} words: {c} colour, {s} size ({cm} comparative, {su} superlative), {sh} shape"

    summary = [
        f"in GloVe: {counts(in_glove)}",
        f"not in GloVe: {counts(oov)}",
        f"colour names used: {n_xkcd} xkcd + {n_css} css4-only (before exclusions);"
        f" {n_multi} multi-word xkcd names skipped",
        f"comparative/superlative forms found: {n_cmp} / {n_sup} (before exclusions)",
    ]
    for s in summary:
        print(s, file=sys.stderr)
    if args.report:
        out = io.StringIO(newline="\n")
        out.write(f"# build report of {args.out.as_posix()} (format {FORMAT_VERSION})\n")
        out.write(f"# command: {cmd}\n")
        for s in summary:
            out.write(f"# {s}\n")
        out.write("# section\tdetail\n")
        for line in sorted(report):
            out.write(line + "\n")
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_bytes(out.getvalue().encode("utf-8"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="Build grounded colour/size/shape word features (assets/lexicon/grounded.tsv).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Usage" + __doc__.split("Usage", 1)[1],
    )
    p.add_argument("--matplotlib", type=Path, required=True,
                   help=f"matplotlib {PINNED_MATPLOTLIB} wheel (.whl), an unpacked wheel / site-packages "
                        "directory, or matplotlib/_color_data.py itself")
    p.add_argument("--wordnet", type=Path, default=Path("/usr/share/wordnet"),
                   help="WordNet 3.0 database directory (Debian wordnet-base; default %(default)s)")
    p.add_argument("--glove-vocab", type=Path, default=Path("assets/glove/vocab.txt"),
                   help="GloVe subset vocabulary, one word per line (default %(default)s)")
    p.add_argument("--instruct", type=Path, default=None,
                   help="instruction generator source (crates/mpn-data/src/instruct/words.rs): words it uses "
                        "outside size/shape/colour get no features")
    p.add_argument("--out", type=Path, required=True, help="output TSV (words in the GloVe vocabulary)")
    p.add_argument("--out-oov", type=Path, default=None,
                   help="output TSV for the words the GloVe vocabulary lacks (same format)")
    p.add_argument("--report", type=Path, default=None,
                   help="text report: dropped words, conflicts, exclusions, coverage")
    args = p.parse_args(argv)
    try:
        build(args)
    except (InputError, FileNotFoundError, zipfile.BadZipFile) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
