"""The apps' shared kit: settings checked by their field metadata, an output folder written
whole or not at all, summaries as summary.json holds them; and the solver's options path."""

from dataclasses import dataclass, field, fields

import numpy as np
import pytest

from appkit.fields import apply, describe, setting
from appkit.output import Run
from appkit.results import inline, omit_if_none, summary_dict
from appkit.settings import load, parse_set
from core_ddp import LinearDynamics, Options, QuadraticCost, solve
from core_ddp.boxqp import box_qp
from core_ddp.options import BoxQPOptions
from core_ddp.policy import Policy


@dataclass(frozen=True)
class Section:
    N: int = setting(10, "steps", positive=True)
    w: tuple = setting((1.0, 2.0), "weights", length=2, nonnegative=True)
    kind: str = setting("a", "which", choices=("a", "b"))
    share: float = setting(0.5, "a fraction", positive=True, at_most=1.0)
    on: bool = setting(True, "switch")


@dataclass(frozen=True)
class Config:
    s: Section = field(default_factory=Section)


@pytest.mark.parametrize("data, match", [
    ({"s": {"N": 0}}, "s.N must be positive, got 0"),
    ({"s": {"N": 1.5}}, "s.N must be an integer, got 1.5"),
    ({"s": {"w": [1.0]}}, r"s.w must be a list of 2 numbers, got \[1.0\]"),
    ({"s": {"w": [1.0, -1.0]}}, "s.w must be >= 0"),
    ({"s": {"w": [1.0, float("inf")]}}, "s.w must hold finite numbers"),
    ({"s": {"kind": "c"}}, r"s.kind must be one of \('a', 'b'\), got 'c'"),
    ({"s": {"share": 1.5}}, "s.share must be at most 1.0, got 1.5"),
    ({"s": {"share": float("nan")}}, "s.share must be a finite number"),
    ({"s": {"on": 1}}, "s.on must be true or false, got 1"),
    ({"s": {"M": 1}}, r"unknown key s.M in config; known: \['N', 'kind', 'on', 'share', 'w'\]"),
    ({"t": {}}, r"unknown section \[t\]"),
])
def test_a_bad_value_is_refused_naming_the_key(data, match):
    with pytest.raises(ValueError, match=match):
        apply(Config(), data)


def test_toml_then_set_overrides_apply_in_order(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[s]\nN = 20\nkind = "b"\n')
    cfg = load(Config, path, parse_set(["s.N=30", "s.w=[0, 3]"]))
    assert (cfg.s.N, cfg.s.kind, cfg.s.w) == (30, "b", (0.0, 3.0))
    path.write_text("[s\n")
    with pytest.raises(ValueError, match="is not valid TOML"):
        load(Config, path)
    with pytest.raises(ValueError, match="cannot read"):
        load(Config, tmp_path / "missing.toml")


def test_every_setting_of_both_apps_says_what_it_is():
    from quadrotor.config import Config as QuadrotorConfig
    from robotarium_app.local.config import AppConfig
    for cls in (QuadrotorConfig, AppConfig):
        described = describe(cls)
        assert len(described) == sum(len(fields(f.default_factory())) for f in fields(cls))
        assert all(d.help for d in described), [d.key for d in described if not d.help]


def test_an_interrupted_run_leaves_the_folder_as_it_was(tmp_path):
    (tmp_path / "summary.json").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with Run(tmp_path) as run:
            run.path("summary.json").write_text("new")
            run.path("figure.png").write_bytes(b"png")
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    assert (tmp_path / "summary.json").read_text() == "old"


def test_a_committed_run_moves_every_file_into_place(tmp_path):
    out, elsewhere = tmp_path / "out", tmp_path / "videos" / "v.gif"
    elsewhere.parent.mkdir()
    with Run(out) as run:
        run.path("sub/a.txt").write_text("a")
        run.path(elsewhere).write_text("video")
        run.path(out.resolve() / "b.txt").write_text("b")
        assert not elsewhere.exists()
        moved = run.commit()
    assert {p.name for p in moved} == {"a.txt", "v.gif", "b.txt"}
    assert (out / "sub" / "a.txt").read_text() == "a" and (out / "b.txt").read_text() == "b"
    assert elsewhere.read_text() == "video"
    assert sorted(p.name for p in out.iterdir()) == ["b.txt", "sub"]      # no staging left


def test_a_run_removes_what_it_replaces_by_nothing_and_what_killed_runs_left(tmp_path):
    (tmp_path / "old_mpc.npz").write_text("stale")
    (tmp_path / "kept.npz").write_text("kept")
    dead = tmp_path / ".staging-999999999"          # no such process
    dead.mkdir()
    (dead / "half.png").write_text("")
    with Run(tmp_path) as run:
        run.remove("old_mpc.npz")
        run.remove("kept.npz")
        run.path("kept.npz").write_text("new")          # written again: not removed
        run.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.npz"]
    assert (tmp_path / "kept.npz").read_text() == "new"


def test_an_unwritable_folder_is_named_before_anything_runs(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="cannot write to the output folder .*file/out"):
        Run(blocker / "out")


def test_ctrl_c_inside_a_compiled_kernel_is_one_line_and_nothing_written(tmp_path, capsys):
    import argparse

    from appkit import cli

    def body(args):
        with Run(tmp_path) as run:
            run.path("summary.json").write_text("new")
            try:                                  # how numba hands on a KeyboardInterrupt
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise SystemError("returned a result with an exception set") from exc

    assert cli.run(argparse.ArgumentParser(), body, []) == 130
    assert capsys.readouterr().err == (f"interrupted: nothing of this run was written; "
                                       f"{tmp_path} is as it was\n")
    assert not list(tmp_path.iterdir())


@dataclass
class Inner:
    a: float


@dataclass
class Outer:
    x: int
    runs: dict = inline()
    extra: Inner | None = omit_if_none()


def test_summary_dict_inlines_and_omits_as_declared():
    assert summary_dict(Outer(1, {"return": Inner(2.0)})) == {"x": 1, "return": {"a": 2.0}}
    assert summary_dict(Outer(1, {}, Inner(3.0))) == {"x": 1, "extra": {"a": 3.0}}


# ---- the solver's one options path -----------------------------------------------------------
@pytest.mark.parametrize("boxqp, match", [
    ({"max_iter": 0}, "boxqp.max_iter must be a positive integer, got 0"),
    ({"armijo": 1.5}, r"boxqp.armijo must be in \(0, 1\), got 1.5"),
    ({"steps": 3}, r"unknown box-QP option\(s\) \['steps'\]"),
    ("fast", "boxqp must be a BoxQPOptions or a dict"),
])
def test_bad_box_qp_options_are_refused_by_name(boxqp, match):
    with pytest.raises(ValueError, match=match):
        Options(boxqp=boxqp)


def test_box_qp_options_reach_the_box_qp():
    # A QP whose solution needs several projected-Newton steps: with max_iter 1 it stops at
    # the iteration limit (result 1) at a worse value than with 50 (a converged result code).
    rng = np.random.default_rng(1)
    A = rng.standard_normal((6, 6))
    H, g = A @ A.T + 0.1 * np.eye(6), 10 * rng.standard_normal(6)
    lo, hi = -np.ones(6), np.ones(6)
    one = box_qp(H, g, lo, hi, np.zeros(6), BoxQPOptions(max_iter=1))
    full = box_qp(H, g, lo, hi, np.zeros(6), Options(boxqp={"max_iter": 50}).boxqp)
    assert one.result == 1 and one.iterations == 1
    assert full.result > 1
    value = full.x @ g + 0.5 * full.x @ H @ full.x
    assert value < one.x @ g + 0.5 * one.x @ H @ one.x


def test_a_warm_start_policy_is_not_changed_by_the_solver():
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    dyn, cost = LinearDynamics(A, B), QuadraticCost(np.eye(2), [[0.1]], 10 * np.eye(2))
    X = np.zeros((11, 2), dtype=np.float32)            # not float64: the old code replaced it
    U, K, k = np.zeros((10, 1)), np.zeros((10, 1, 2)), np.zeros((10, 1))
    policy = Policy(X, U, K, k)
    solve(dyn, cost, np.array([1.0, 0.0]), policy)
    assert policy.X is X and policy.U is U and policy.K is K and policy.k is k
    assert X.dtype == np.float32 and not X.any()


@pytest.mark.parametrize("template, values, expected", [
    ("{n:#iteration}", {"n": 1}, "1 iteration"),
    ("{n:#iteration}", {"n": 0}, "0 iterations"),
    ("{n:#failed re-plan|failed re-plans|no failed re-plan}", {"n": 0}, "no failed re-plan"),
    ("{n:#failed re-plan|failed re-plans|no failed re-plan}", {"n": 3}, "3 failed re-plans"),
    ("{e:errors}", {"e": {"boundary": 0, "collision": 0, "actuator": 0}}, "no errors"),
    ("{e:errors}", {"e": {"boundary": 0, "collision": 1, "actuator": 0}}, "1 collision error"),
    ("{e:errors}", {"e": {"boundary": 2, "collision": 0, "actuator": 5}},
     "2 boundary and 5 actuator errors"),
    ("{e:errors}", {"e": {"boundary": 2, "collision": 1, "actuator": 5}},
     "2 boundary, 1 collision and 5 actuator errors"),
])
def test_a_template_says_counts_in_words(template, values, expected):
    from appkit.document import fill
    assert fill(template, values) == expected


@pytest.mark.parametrize("metres, expected", [
    (9.89949, "9.90 m"), (33.42, "33.4 m"), (0.026, "2.60 cm"), (0.0099999, "10.0 mm"),
    (0.005, "5.00 mm"), (1.95e-9, "1.95 nm"), (-0.17, "-17.0 cm"), (0.0, "0 m"),
    ([1.0, 0.01], "1.00 m, 1.00 cm")])
def test_a_length_prints_in_the_unit_that_suits_its_size(metres, expected):
    from appkit.document import fill
    assert fill("{d:.3length}", {"d": metres}) == expected


@pytest.mark.parametrize("texts, message", [
    (["$$a$$ #x", "$$b$$ #x"], "labels two equations #x"),
    (["as [#y] shows"], r"refers to equation \[#y\]"),
    (["after [@nobody]"], r"cites \[@nobody\], which no section's references list"),
])
def test_a_bad_equation_label_or_citation_names_itself(texts, message):
    from appkit.document import Numbering
    with pytest.raises(ValueError, match=message):
        Numbering([{"text": texts, "references": {"a": "A."}}])


def test_typeset_maths_is_kept_between_runs_and_a_damaged_copy_is_typeset_again(
        tmp_path, monkeypatch):
    """The report's maths from the cache is matplotlib's own image, pixel for pixel, with
    its depth; a damaged cached file is typeset again and replaced; a cache that cannot be
    written only skips the keeping."""
    from matplotlib import mathtext
    from matplotlib.font_manager import FontProperties
    from PIL import Image

    from appkit import report
    from core_ddp import codegen
    monkeypatch.setattr(codegen, "CACHE_DIR", tmp_path / "cache")
    tex, size = r"V_{xx} = Q_{xx} + K^T Q_{uu} K", 10.0
    ref = tmp_path / "ref.png"
    depth = mathtext.math_to_image(f"${tex}$", ref, prop=FontProperties(size=size),
                                   dpi=report._Maths.DPI, format="png")
    pixels = np.asarray(Image.open(ref))

    def typeset(folder):
        folder.mkdir()
        png, w, h, d = report._Maths(folder, 400.0)._render(tex, size)
        assert np.array_equal(np.asarray(Image.open(png)), pixels)
        assert d == depth and (w, h) == (pixels.shape[1] * 72 / report._Maths.DPI,
                                         pixels.shape[0] * 72 / report._Maths.DPI)
    typeset(tmp_path / "a")
    cached = report.maths_cache(tex, size, report._Maths.DPI)
    assert cached.is_file()
    real = mathtext.math_to_image

    def refused(*args, **kwargs):
        raise AssertionError("typeset again although it is in the cache")
    monkeypatch.setattr(mathtext, "math_to_image", refused)
    typeset(tmp_path / "b")
    cached.write_bytes(b"damaged")
    monkeypatch.setattr(mathtext, "math_to_image", real)
    typeset(tmp_path / "c")
    assert Image.open(cached).text["depth"] == repr(float(depth))
    (tmp_path / "a file").write_text("")   # a cache folder that cannot be made: not kept
    monkeypatch.setattr(codegen, "CACHE_DIR", tmp_path / "a file")
    typeset(tmp_path / "d")
    assert (tmp_path / "a file").read_text() == ""
