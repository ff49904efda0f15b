"""The index a newcomer opens (``runs/index.html``, as ``opspace demo`` lays it out): one card per
scenario with the metrics it declares (``KEY_METRICS``), their values as in its metrics.json, and
the first sentence of its description, cut at a sentence's end."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import pytest

from opspace import scenarios
from opspace.report import format_value, write_index
from opspace.report.html import first_sentence, write_report

TEAM = {"carry", "carry-3", "guided"}  # run here with their headline variant only


class Cards(HTMLParser):
    """Each card of the index: its run folder (the <code> of its body), description, metric rows."""

    def __init__(self):
        super().__init__()
        self.cards: list[dict] = []
        self._stack: list[str] = []
        self._text = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "div" and a.get("class") == "card":
            self.cards.append({"codes": [], "ps": [], "rows": []})
        if tag in ("code", "p", "td"):
            self._text = ""
        if tag == "tr" and self.cards:
            self.cards[-1]["rows"].append([])
        self._stack.append(tag)

    def handle_endtag(self, tag):
        if not self.cards:
            return
        card = self.cards[-1]
        if tag == "code" and "td" not in self._stack:
            card["codes"].append(self._text)
        elif tag == "p":
            card["ps"].append(self._text)
        elif tag == "td":
            card["rows"][-1].append(self._text)
        while self._stack and self._stack.pop() != tag:
            pass

    def handle_data(self, data):
        self._text += data


@pytest.fixture(scope="module")
def index(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for name in scenarios.names():
        options = {"variants": "headline"} if name in TEAM else {}
        scenarios.run(name, scenarios.RunConfig(out=root / name, duration=0.6, progress=False,
                                                video=False, report=False, options=options))
        write_report(root / name, make_plots=False, thumbnail=False)  # the page the index links
    return root, write_index(root)


def test_every_scenario_declares_key_metrics():
    for name in scenarios.names():
        keys = scenarios.get(name).KEY_METRICS
        assert 3 <= len(keys) <= 5 and len(set(keys)) == len(keys), name


def test_each_card_shows_its_declared_metrics_with_the_values_of_its_metrics_json(index):
    root, page = index
    parser = Cards()
    parser.feed(page.read_text(encoding="utf-8"))
    cards = {c["codes"][0]: c for c in parser.cards}
    assert set(cards) == set(scenarios.names())
    for name, card in cards.items():
        metrics = json.loads((root / name / "metrics.json").read_text())
        meta = json.loads((root / name / "meta.json").read_text())
        declared = list(scenarios.get(name).KEY_METRICS)
        assert meta["key_metrics"] == declared, name
        # the rows: exactly the declared keys, in that order, each with its metrics.json value
        assert [r[0] for r in card["rows"]] == declared, (name, card["rows"])
        for key, value, _unit in card["rows"]:
            assert key in metrics, (name, key, sorted(metrics))
            shown = value.removeprefix("✔ ").removeprefix("✘ ")
            assert shown == format_value(metrics[key]), (name, key, value, metrics[key])


def test_card_descriptions_end_at_a_sentence(index):
    root, page = index
    parser = Cards()
    parser.feed(page.read_text(encoding="utf-8"))
    for card in parser.cards:
        name = card["codes"][0]
        desc = " ".join(scenarios.get(name).DESCRIPTION.split())
        text = card["ps"][-1]
        assert text.endswith("."), (name, text)
        assert desc.startswith(text), (name, text)  # the description's own words, from its start
        # cut where a sentence ends: the rest starts a new one (an upper-case word), or is empty
        rest = desc[len(text):]
        assert rest == "" or re.match(r" [\"'(“]?[A-Z]", rest), (name, rest[:40])
        assert not re.search(r"\b(Fig|Eq|e\.g|i\.e|cf)\.$", text), (name, text)


def test_first_sentence_on_abbreviations_units_and_a_single_sentence():
    assert first_sentence("The paper's Fig. 6/7 shows it. Then more.") == \
        "The paper's Fig. 6/7 shows it."
    assert first_sentence("Pressing with 20 N. The effector runs.") == "Pressing with 20 N."
    assert first_sentence("See e.g. Khatib (1987). Next.") == "See e.g. Khatib (1987)."
    assert first_sentence("Speed 0.5 m/s, then 0.3 m/s. Done.") == "Speed 0.5 m/s, then 0.3 m/s."
    assert first_sentence("one   sentence\nno stop") == "one sentence no stop."
    assert first_sentence("Really? Yes.") == "Really?"
