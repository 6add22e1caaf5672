"""The documentation against the code: links resolve, documented commands parse, the module table is whole and in order."""

import itertools
import re
import shlex
from pathlib import Path

import pytest

from gonio.cli import build_parser
from gonio.errors import GonioError

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def page_id(path):
    return str(path.relative_to(ROOT))


# ---------------------------------------------------------------------------
# Reading markdown: code blocks, prose, inline code


FENCE = re.compile(r"^\s*(```|~~~)")


def split_markdown(text):
    """``(code, prose)``: code lines (fenced and indented blocks) and prose lines, each as ``(line number, text)``."""
    code, prose = [], []
    fenced = False
    previous_blank = True
    in_indented = False
    for number, line in enumerate(text.split("\n"), 1):
        if FENCE.match(line):
            fenced = not fenced
            previous_blank = False
            in_indented = False
            continue
        if fenced:
            code.append((number, line))
            continue
        blank = not line.strip()
        indented = line.startswith("    ") or line.startswith("\t")
        if indented and not blank and (previous_blank or in_indented):
            code.append((number, line))
            in_indented = True
        else:
            prose.append((number, line))
            in_indented = in_indented and blank  # a blank line may sit inside an indented block
        previous_blank = blank
    return code, prose


def paragraphs(prose):
    """Prose lines joined into paragraphs (inline code may wrap across lines): ``(first line number, text)``."""
    paragraph, first = [], None
    for number, line in [*prose, (None, "")]:
        if line.strip():
            if not paragraph:
                first = number
            paragraph.append(line.strip())
        elif paragraph:
            yield first, " ".join(paragraph)
            paragraph = []


INLINE_CODE = re.compile(r"(`+)(.+?)\1")


def without_inline_code(text):
    return INLINE_CODE.sub("", text)


# ---------------------------------------------------------------------------
# Links


LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def links(path):
    _, prose = split_markdown(path.read_text())
    for number, text in paragraphs(prose):
        for target in LINK.findall(without_inline_code(text)):
            yield number, target


def relative_links():
    for path in PAGES:
        for number, target in links(path):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # http:, https:, mailto:, ...
                continue
            yield pytest.param(path, number, target, id=f"{page_id(path)}:{number}:{target}")


@pytest.mark.parametrize(("path", "number", "target"), list(relative_links()))
def test_relative_link_resolves(path, number, target):
    file_part = target.split("#", 1)[0]
    resolved = (path.parent / file_part).resolve() if file_part else path
    assert resolved.exists(), f"{page_id(path)}:{number}: link to {target!r}: {resolved} does not exist"


def test_pages_have_links():
    """The front page links every page of the guide, and the guide's contents list them all."""
    guide = sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.name != "README.md")
    front = {target.split("#")[0] for _, target in links(ROOT / "README.md")}
    contents = {target.split("#")[0] for _, target in links(ROOT / "docs" / "README.md")}
    assert [name for name in guide if f"docs/{name}" not in front] == []
    assert [name for name in guide if name not in contents] == []


# ---------------------------------------------------------------------------
# Commands


def code_commands(code):
    for number, line in code:
        for part in line.split("&&"):
            part = part.strip()
            if part.startswith("gonio "):
                yield number, part


def inline_commands(prose):
    for number, text in paragraphs(prose):
        for _, span in INLINE_CODE.findall(text):
            span = span.strip()
            if span.startswith("gonio "):
                yield number, span


def documented_commands():
    for path in PAGES:
        code, prose = split_markdown(path.read_text())
        found = list(code_commands(code)) + list(inline_commands(prose))
        for number, line in sorted(found):
            yield pytest.param(path, number, line, id=f"{page_id(path)}:{number}:{line[:60]}")


PLACEHOLDER = re.compile(r"\b[A-Z][A-Z0-9_]+\b")  # SCENE, TABLE, OTHER.h5, DIR/SCENE_*.h5, tcp://HOST:8786

# A sample for the value of each option a placeholder may stand for, and for each command's positional argument.
OPTION_SAMPLES = {
    "--scheduler": "local:2",
    "--vary": "surface.alpha=0.1,0.2",
    "--table": "other.h5",
    "--model": "beckmann",
    "--wi": "30,0",
    "--wo": "30,180",
    "--incident": "40,0",
    "--format": "rgl",
    "--fix": "alpha",
    "--dataset": "heights",
    "--boundary": "periodic",
    "--side": "interior",
    "--error": "surface",
    "--interpolation": "linear",
    "--weight": "projected",
    "--channel": "0",
}
OUTPUT_SAMPLES = {
    "simulate": "out.h5",
    "sweep": "outdir",
    "export": "material.bsdf",
    "report": "page.html",
}
POSITIONAL_SAMPLES = {
    "scene": "heightfields/gaussian_a04.toml",
    "surface": "heightfields/gaussian_a04.toml",
    "table": "outputs/gaussian_a04.h5",
}
POSITIONAL = {"simulate": "scene", "sweep": "scene", "plan": "scene", "surface": "surface"}  # the others: "table"


def option_sample(command, option):
    if option in ("-o", "--output", "--output-dir"):
        return OUTPUT_SAMPLES.get(command, "fig.png")
    return OPTION_SAMPLES.get(option, "1")


def takes_value(parser_actions, option):
    action = parser_actions.get(option)
    return action is not None and action.nargs != 0


def subcommand_actions(words):
    """The options of the (sub)command the words name: ``{option string: action}``."""
    parser = build_parser()
    for word in words:
        subparsers = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        if not subparsers or word not in subparsers[0].choices:
            break
        parser = subparsers[0].choices[word]
    return {s: a for a in parser._actions for s in a.option_strings}


def variants(tokens):
    """Every reading of a documented line: ``[optional groups]`` kept, ``a|b`` alternatives taken in turn."""
    groups, i = [], 0
    while i < len(tokens):
        token = tokens[i]
        if token.startswith("["):
            group = []
            while True:
                group.append(tokens[i])
                if tokens[i].endswith("]"):
                    break
                i += 1
                if i == len(tokens):
                    raise ValueError(f"unclosed [ in {' '.join(tokens)!r}")
            group[0] = group[0][1:]
            group[-1] = group[-1][:-1]
            group = [t for t in group if t]
            alternatives, current = [], []
            for t in group:
                if t == "|":
                    alternatives.append(current)
                    current = []
                else:
                    current.append(t)
            alternatives.append(current)
            groups.append(alternatives)
        else:
            groups.append([[token]])
        i += 1
    for choice in itertools.product(*groups):
        words = [t for alternative in choice for t in alternative]
        split = [t.split("|") if "|" in t and not t.startswith("|") else [t] for t in words]
        yield from (list(v) for v in itertools.product(*split))


def with_samples(words):
    """The words with placeholders (ALL-CAPS words, ``...``) replaced by sample values, or dropped."""
    command = words[0] if words else ""
    actions = subcommand_actions(words)
    positional = POSITIONAL_SAMPLES[POSITIONAL.get(command, "table")]
    out = []
    for word in words:
        after_option = bool(out) and out[-1].startswith("-") and takes_value(actions, out[-1])
        if word in ("...", "\u2026"):
            if after_option:
                out.append(option_sample(command, out[-1]))
        elif PLACEHOLDER.search(word):
            out.append(option_sample(command, out[-1]) if after_option else positional)
        else:
            out.append(word)
    return out


REQUIRED = re.compile(r"the following arguments are required: (.*?)(?: \(see '|$)")


def parse(words):
    """Parse as ``gonio`` would, filling in arguments a prose mention leaves out; the error message, or None."""
    words = list(words)
    for _ in range(8):
        try:
            build_parser().parse_args(words)
            return None
        except (GonioError, SystemExit) as error:
            message = str(error)
        missing = REQUIRED.search(message)
        if not missing:
            return message
        command = words[0] if words else ""
        filled = False
        for name in (m.strip() for m in missing.group(1).split(",")):
            option = name.split("/")[-1]
            if option.startswith("-"):
                words += [option, option_sample(command, option)]
                filled = True
            elif name in POSITIONAL_SAMPLES:
                words.append(POSITIONAL_SAMPLES[name])
                filled = True
        if not filled:
            return message
    return message


@pytest.mark.parametrize(("path", "number", "line"), list(documented_commands()))
def test_documented_command_parses(path, number, line, monkeypatch):
    monkeypatch.chdir(ROOT)  # figure outputs are checked against their directory
    text = re.sub(r"\s+#.*$", "", line)
    tokens = shlex.split(text)
    assert tokens[0] == "gonio"
    failures = []
    for words in variants(tokens[1:]):
        argv = with_samples(words)
        known = subcommand_actions(argv)
        # argparse takes an abbreviation of an option too: the docs write each one in full.
        unknown = [w for w in argv if re.match(r"^--?[A-Za-z]", w) and w.split("=")[0] not in known]
        if unknown:
            failures.append(f"gonio {' '.join(argv)}: no such option {', '.join(unknown)}")
            continue
        message = parse(argv)
        if message is not None:
            failures.append(f"gonio {' '.join(argv)}: {message}")
    assert not failures, f"{page_id(path)}:{number}: {line!r} does not parse:\n" + "\n".join(failures)


def test_commands_are_found():
    """The command lines the tests above check are really there: in code blocks, indented blocks and inline code."""
    lines = [p.values[2] for p in documented_commands()]
    assert "gonio simulate" in lines  # README's indented block, after `python -m pip install . &&`
    assert any(line.startswith("gonio lookup outputs/gaussian_a04.h5 --wi") for line in lines)  # a fenced block
    assert "gonio lookup --interpolation linear" in lines  # inline code wrapped across two lines


def test_placeholders_become_samples():
    assert list(variants(["fit", "T", "--model", "ggx|ward", "[--anisotropic]"])) == [
        ["fit", "T", "--model", "ggx", "--anisotropic"],
        ["fit", "T", "--model", "ward", "--anisotropic"],
    ]
    assert with_samples(["sweep", "SCENE", "--vary", "SECTION.KEY=V1,V2,..."]) == [
        "sweep",
        "heightfields/gaussian_a04.toml",
        "--vary",
        "surface.alpha=0.1,0.2",
    ]
    assert parse(["simulate", "--no-such-flag"]) is not None
    assert "--interp" not in subcommand_actions(["lookup"])  # an abbreviation parses, but is not an option
    assert parse(["report"]) is None  # a mention of the command alone: its table is filled in


# ---------------------------------------------------------------------------
# The module table


def module_table():
    """The modules docs/modules.md lists, in its order."""
    names = []
    for line in (ROOT / "docs" / "modules.md").read_text().split("\n"):
        match = re.match(r"^\|\s*`([A-Za-z0-9_]+)\.py`\s*\|", line)
        if match:
            names.append(match.group(1))
    return names


def test_module_table_lists_every_module():
    listed = module_table()
    present = sorted(p.stem for p in (ROOT / "gonio").glob("*.py") if p.name != "__init__.py")
    assert len(listed) == len(set(listed)), "a module is listed twice"
    assert sorted(set(present) - set(listed)) == [], "modules missing from docs/modules.md"
    assert sorted(set(listed) - set(present)) == [], "docs/modules.md lists modules that do not exist"


def test_module_table_in_the_order_data_flows():
    import grimp  # import-linter's graph (the test extra)

    graph = grimp.build_graph("gonio")
    listed = module_table()
    position = {name: i for i, name in enumerate(listed)}
    wrong = []
    for name in listed:
        for imported in sorted(graph.find_modules_directly_imported_by(f"gonio.{name}")):
            other = imported.removeprefix("gonio.")
            if other in position and position[other] > position[name]:
                wrong.append(f"{name}.py imports {other}.py, listed after it")
    assert not wrong, "\n".join(wrong)
