"""Navigator ensembles: the averaged choice by hand, the run folder's round trip through every loader,
and the members that cannot choose together refused."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from torch import nn

from conftest import assert_user_error, run_cli
from navigator_states import batch_of, random_states
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import CONFIG_FILE, load_checkpoint, save_checkpoint
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.shipped import SHIPPED_DIR
from trajwp.models.ten_ensemble import TENEnsemble
from trajwp.models.weights import WEIGHTS_FILE
from trajwp.nav.navigator_checkpoint import VOCAB_FILE, load_bundle, navigator_identity
from trajwp.nav.navigator_ensemble import ENSEMBLE_FIELD, SOURCES_FIELD
from trajwp.nav.navigator_ensemble_writer import write_navigator_ensemble

SHIPPED_NAVIGATOR = SHIPPED_DIR / "ten"


class FixedLogits(nn.Module):
    """A member that gives the same logits (B, N) whatever the batch."""

    def __init__(self, logits: list[list[float]], config: TENConfig) -> None:
        super().__init__()
        self.config = config
        self.logits = torch.tensor(logits)

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        return {"logits": self.logits}


def test_the_ensemble_takes_the_slot_of_the_largest_mean_log_probability():
    # Member A: p = (0.6, 0.4, 0); member B: p = (0.3, 0.7, 0); slot 2 is no candidate for either.
    # Mean log-probabilities: slot 0 (ln 0.6 + ln 0.3) / 2 = ln sqrt(0.18) = ln 0.424, slot 1 ln sqrt(0.28) = ln 0.529:
    # slot 1, though member A, the more confident of the two about its own choice, prefers slot 0.
    inf = float("inf")
    config = TENConfig()
    a = FixedLogits([[math.log(0.6), math.log(0.4), -inf]], config)
    b = FixedLogits([[math.log(0.3), math.log(0.7), -inf]], config)
    out = TENEnsemble([a, b])({})
    assert out["logits"][0, 0].item() == pytest.approx(math.log(math.sqrt(0.18)), abs=1e-6)
    assert out["logits"][0, 1].item() == pytest.approx(math.log(math.sqrt(0.28)), abs=1e-6)
    assert out["logits"][0, 2].item() == -inf  # ruled out stays ruled out
    assert int(out["logits"].argmax()) == 1
    assert out["member_log_probs"].shape == (2, 1, 3)


def test_members_that_read_other_states_are_refused():
    first = FixedLogits([[0.0]], TENConfig(node_feature_dim=8))
    other = FixedLogits([[0.0]], TENConfig(node_feature_dim=9))
    with pytest.raises(TrajwpError, match="node_feature_dim: 8 vs 9"):
        TENEnsemble([first, other])
    with pytest.raises(TrajwpError, match="at least one member"):
        TENEnsemble([])


def _member(folder: Path, seed: int, agent_changes: dict | None = None) -> Path:
    """A single navigator: a copy of the shipped navigator's member 0 with its weights perturbed by
    ``seed`` (0: as shipped), its predictors named by absolute path, its acting settings changed by
    ``agent_changes``."""
    data = json.loads((SHIPPED_NAVIGATOR / CONFIG_FILE).read_text())
    data = {key: value for key, value in data.items() if key not in (ENSEMBLE_FIELD, SOURCES_FIELD)}
    _, ten = load_checkpoint(SHIPPED_NAVIGATOR)
    if seed:
        generator = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for parameter in ten.parameters():
                parameter.add_(0.05 * torch.randn(parameter.shape, generator=generator))
    extra = {k: v for k, v in data.items() if k not in ("model", "config")}
    for key in ("twp", "cwp", "view_encoder"):
        if extra.get(key):
            extra[key] = str((SHIPPED_NAVIGATOR / extra[key]).resolve())
    extra["agent"] = extra["agent"] | (agent_changes or {})
    save_checkpoint(folder, "ten", ten, extra)
    shutil.copy2(SHIPPED_NAVIGATOR / VOCAB_FILE, folder / VOCAB_FILE)
    return folder


@pytest.fixture(scope="module")
def members(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("members")
    return [_member(root / f"m{seed}", seed) for seed in range(3)]


def test_an_ensemble_folder_loads_as_a_navigator_that_averages_its_members(members, tmp_path):
    out = write_navigator_ensemble(members, tmp_path / "ensemble")
    bundle = load_bundle(out)
    assert isinstance(bundle.ten, TENEnsemble) and len(bundle.ten.members) == 3
    singles = [load_bundle(member) for member in members]
    assert bundle.agent_config == singles[0].agent_config and bundle.vocab == singles[0].vocab
    for loaded, single in zip(bundle.ten.members, singles, strict=True):
        for a, b in zip(loaded.state_dict().values(), single.ten.state_dict().values(), strict=True):
            assert torch.equal(a, b)
    config = bundle.ten.config
    states = random_states(
        4, node_width=config.node_feature_dim, map_width=config.map_feature_dim, grid=config.metric_grid
    )
    batch = batch_of(states)
    with torch.no_grad():
        expected = torch.stack([torch.log_softmax(s.ten(batch)["logits"], dim=-1) for s in singles]).mean(dim=0)
        got = bundle.ten(batch)["logits"]
    assert torch.allclose(got, expected, atol=1e-6)
    # the members do disagree somewhere, or the test would not tell an ensemble from member 0
    with torch.no_grad():
        choices = [single.ten(batch)["logits"].argmax(dim=1) for single in singles]
    assert any(not torch.equal(choices[0], c) for c in choices[1:])
    identity = navigator_identity(out)
    assert (
        len(identity["members"]) == 2 and identity["weights_sha256"] == navigator_identity(members[0])["weights_sha256"]
    )


def test_the_ensemble_ships_with_its_members(members, tmp_path):
    from trajwp.pipeline.ship import _ship_model

    out = write_navigator_ensemble(members[:2], tmp_path / "ensemble")
    shipped_set = tmp_path / "set"
    for name in ("twp", "encoder"):
        shutil.copytree(SHIPPED_DIR / name, shipped_set / name)
    _ship_model(out, shipped_set / "ten")
    shipped = json.loads((shipped_set / "ten" / CONFIG_FILE).read_text())
    assert shipped["twp"] == "../twp" and shipped["view_encoder"] == "../encoder"
    assert SOURCES_FIELD not in shipped and shipped["ensemble"] == ["members/1"]
    assert (shipped_set / "ten" / "members" / "1" / WEIGHTS_FILE).read_bytes() == (
        members[1] / WEIGHTS_FILE
    ).read_bytes()
    bundle = load_bundle(shipped_set / "ten")
    assert isinstance(bundle.ten, TENEnsemble) and len(bundle.ten.members) == 2


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ("agent", "agent.max_decisions: 15 vs 10"),
        ("vocab", "another vocabulary"),
        ("ensemble", "already an ensemble"),
        ("kind", "not a trained navigator"),
    ],
)
def test_navigators_that_cannot_choose_together_are_refused(members, tmp_path, change, expected):
    other = tmp_path / "other"
    if change == "agent":
        _member(other, 5, {"max_decisions": 10})
    elif change == "vocab":
        _member(other, 5)
        words = json.loads((other / VOCAB_FILE).read_text())
        words["word_list"] = [*words["word_list"][:-1], "zyzzyva"]
        (other / VOCAB_FILE).write_text(json.dumps(words))
    elif change == "ensemble":
        write_navigator_ensemble(members[:2], other)
    else:
        shutil.copytree(SHIPPED_DIR / "twp", other)
    out = tmp_path / "ensemble"
    with pytest.raises(TrajwpError, match=expected):
        write_navigator_ensemble([members[0], other], out)
    assert not out.exists()  # nothing written


def test_the_command_writes_an_ensemble_and_refuses_bad_input_in_one_line(members, tmp_path, capsys):
    out = tmp_path / "ensemble"
    code, stdout, _ = run_cli(
        capsys, ["train", "ensemble", "--navigator", str(members[0]), "--navigator", str(members[1]), "--out", str(out)]
    )
    assert code == 0 and "an ensemble of 2 navigators" in stdout
    assert json.loads((out / CONFIG_FILE).read_text())["ensemble"] == ["members/1"]
    code, _, err = run_cli(
        capsys, ["train", "ensemble", "--navigator", str(members[0]), "--out", str(tmp_path / "one")]
    )
    assert_user_error(code, err, "at least two navigators")
    code, _, err = run_cli(
        capsys, ["train", "ensemble", "--navigator", str(members[0]), "--navigator", str(members[1]), "--out", str(out)]
    )
    assert_user_error(code, err, "is not an empty folder")


def test_a_missing_or_damaged_member_is_named(members, tmp_path):
    out = write_navigator_ensemble(members[:2], tmp_path / "ensemble")
    (out / "members" / "1" / WEIGHTS_FILE).write_bytes(b"not safetensors")
    with pytest.raises(TrajwpError, match="members/1"):
        load_bundle(out)
    shutil.rmtree(out / "members" / "1")
    with pytest.raises(TrajwpError, match=r"ensemble member .*missing"):
        load_bundle(out)
    data = json.loads((out / CONFIG_FILE).read_text())
    (out / CONFIG_FILE).write_text(json.dumps(data | {"ensemble": ["../m1"]}))
    with pytest.raises(TrajwpError, match="not a list of its member folders"):
        load_bundle(out)


def test_a_word_member_of_another_vocabulary_size_is_refused_at_load(members, tmp_path):
    out = write_navigator_ensemble(members[:2], tmp_path / "ensemble")
    member = out / "members" / "1"
    config = json.loads((member / CONFIG_FILE).read_text())
    _, ten = load_checkpoint(member)
    text = replace(ten.config.text, vocab_size=ten.config.text.vocab_size + 1)
    assert isinstance(text, TextConfig)
    bigger = type(ten)(replace(ten.config, text=text))
    save_checkpoint(member, "ten", bigger, {k: v for k, v in config.items() if k not in ("model", "config")})
    with pytest.raises(TrajwpError, match="vocab_size"):
        load_bundle(out)


def test_tables_run_with_member_0_alone_do_not_ship_beside_the_ensemble(members, tmp_path):
    from trajwp.pipeline.ship import NAV_BENCHMARK_FILE, _check_benchmark

    ensemble = write_navigator_ensemble(members[:2], tmp_path / "ensemble")
    tables = tmp_path / "tables"
    tables.mkdir()
    for run, accepted in ((members[0], False), (ensemble, True)):
        (tables / NAV_BENCHMARK_FILE).write_text(json.dumps({"agents": {"twp": str(run)}}))
        if accepted:
            assert _check_benchmark(tables, {"twp": ensemble})["agents"] == {"twp": str(ensemble)}
        else:
            with pytest.raises(TrajwpError, match="members' included"):
                _check_benchmark(tables, {"twp": ensemble})
