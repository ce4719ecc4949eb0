"""Read the word lists of the instruction generator (``crates/mpn-data/src/instruct/words.rs``).

Shared by ``build_grounded.py`` (which words the generator uses in a non-feature role)
and ``proxy.py`` (the training and held-out synonyms of every bowl feature). The Rust
source is parsed with regular expressions that match its current layout; any change
that breaks them is an error naming the file, never a silent empty list.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

_STR = re.compile(r'"([^"\\]*)"')


class InstructParseError(RuntimeError):
    pass


@dataclass(frozen=True)
class FeatureLexicon:
    feature: str  # "color", "size" or "shape"
    value: str  # "red", ..., "large", "small", "round", "square"
    train: tuple[str, ...]
    held_out: tuple[str, ...]


@dataclass(frozen=True)
class InstructLists:
    features: tuple[FeatureLexicon, ...]
    # word lists of the other slots: name -> (train, held_out)
    others: dict[str, tuple[tuple[str, ...], tuple[str, ...]]]
    template_words: tuple[str, ...]
    phrase_words: tuple[str, ...]

    def feature_words(self) -> set[str]:
        return {w for f in self.features for w in f.train + f.held_out}

    def non_feature_words(self) -> set[str]:
        """Every word the generator writes that is not a size, shape or colour word."""
        words = set(self.template_words) | set(self.phrase_words)
        for train, held in self.others.values():
            words.update(train)
            words.update(held)
        return words - self.feature_words()


def _strings(text: str) -> tuple[str, ...]:
    return tuple(_STR.findall(text))


def _strip_comments(src: str) -> str:
    # Line comments only (the file has no block comments); keeps string literals intact
    # because no literal in the lists contains "//".
    return "\n".join(line.split("//", 1)[0] for line in src.splitlines())


def read_instruct(path: Path) -> InstructLists:
    # The generator is a module directory (crates/mpn-data/src/instruct/): read every file.
    if path.is_dir():
        files = sorted(path.glob("*.rs"))
    elif path.is_file():
        files = [path]
    else:
        files = []
    if not files:
        raise FileNotFoundError(f"instruction generator source not found: {path}")
    src = _strip_comments("\n".join(f.read_text(encoding="utf-8") for f in files))

    others: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
    # Multi-word entries ("could you") contribute each word.
    for m in re.finditer(r"pub const (\w+): Lexicon = Lexicon \{(.*?)\};", src, re.S):
        body = m.group(2)
        t = re.search(r"train: &\[(.*?)\]", body, re.S)
        h = re.search(r"held_out: &\[(.*?)\]", body, re.S)
        if not t or not h:
            raise InstructParseError(f"{path}: cannot read lexicon {m.group(1)}")
        split = lambda xs: tuple(w for x in xs for w in x.split(" "))  # noqa: E731
        others[m.group(1)] = (split(_strings(t.group(1))), split(_strings(h.group(1))))
    if not others:
        raise InstructParseError(f"{path}: no `pub const X: Lexicon` found")

    features: list[FeatureLexicon] = []
    for feat in ("color", "size", "shape"):
        # The hand-written synonyms: `{feat}_words`, or `base_{feat}_words` where the public
        # function adds derived forms (the size words' comparatives) at run time.
        arms = []
        for fm in re.finditer(
            rf"fn (?:base_)?{feat}_words\([^)]*\) -> Lexicon \{{(.*?)\n\}}", src, re.S
        ):
            arms = re.findall(
                r"\w+::(\w+) => Lexicon \{\s*train: &\[(.*?)\],\s*held_out: &\[(.*?)\],?\s*\}",
                fm.group(1),
                re.S,
            )
            if len(arms) >= 2:
                break
        if len(arms) < 2:
            raise InstructParseError(f"{path}: cannot read the arms of `{feat}_words`")
        for value, train, held in arms:
            features.append(
                FeatureLexicon(feat, value.lower(), _strings(train), _strings(held))
            )

    tm = re.search(r"pub const TEMPLATES: \[Template; \d+\] = \[(.*?)\];", src, re.S)
    if not tm:
        raise InstructParseError(f"{path}: cannot find `pub const TEMPLATES`")
    tpl_words: set[str] = set()
    for text in re.findall(r'\b[th]\("([^"]*)"\)', tm.group(1)):
        tpl_words.update(w for w in text.split(" ") if w and not w.startswith("{"))
    pm = re.search(r"const PHRASE_WORDS: \[&str; \d+\] = \[(.*?)\];", src, re.S)
    if not pm:
        raise InstructParseError(f"{path}: cannot find `const PHRASE_WORDS`")
    return InstructLists(
        features=tuple(features),
        others=others,
        template_words=tuple(sorted(tpl_words)),
        phrase_words=_strings(pm.group(1)),
    )
