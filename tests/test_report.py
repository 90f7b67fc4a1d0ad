"""report.pdf as a document, read back with pdfplumber: one page size, nothing outside a
page, the cover's team, every number it quotes present in summary.json; and the videos,
read back frame by frame with imageio."""

import json
import re
from dataclasses import replace

import numpy as np
import pdfplumber
import pytest

from appkit import report, results
from appkit.document import ReportConfig, fill, quoted_keys
from appkit.fields import as_dict
from appkit.output import Run
from appkit.report import SCIENTIFIC
from quadrotor import config, part1, part2, part3

SHORT = {"part1": {"N": 200}, "model": {"dt": 0.04},
         "part2": {"horizon": 25, "tradeoff_horizons": [10, 25], "tradeoff_iterations": [1],
                   "seeds": 3},
         "part3": {"alphas": [0.1, 1.0]}}


@pytest.fixture(scope="module")
def parts():
    cfg = config.load(overrides=SHORT)
    p1 = part1.run(cfg)
    return cfg, [p1, part2.run(cfg, p1, progress=False), part3.run(cfg, p1, progress=False)]


@pytest.fixture(scope="module")
def written(tmp_path_factory, parts):
    """The report of `parts` written once, for the tests that only read it: its folder."""
    folder = tmp_path_factory.mktemp("report")
    write(folder, *parts)
    return folder


def write(folder, cfg, parts, report_config=None):
    for p in parts:
        p.videos = {}
    with Run(folder) as run:
        results.write(run, parts, "python -m quadrotor all", as_dict(cfg),
                      close_figures=False, report_config=report_config)
        run.commit()
    return folder / "report.pdf"


def test_every_page_is_one_size_and_holds_its_text(written):
    with pdfplumber.open(written / "report.pdf") as pdf:
        sizes = {(round(p.width), round(p.height)) for p in pdf.pages}
        assert sizes == {(595, 842)}                         # A4, every page
        assert len(pdf.pages) >= 10
        for page in pdf.pages:
            for ch in page.chars:
                assert 0 <= ch["x0"] and ch["x1"] <= page.width, (page.page_number, ch["text"])
                assert 0 <= ch["top"] and ch["bottom"] <= page.height, (page.page_number,
                                                                         ch["text"])
        text = "\n".join(p.extract_text() or "" for p in pdf.pages)
    assert "Contents" in text and "Appendix A. Parameters" in text
    assert "Every setting" not in text          # saved with the results, not printed
    # a cover without course or team: blanks to fill by hand, no instructions, no author
    with pdfplumber.open(written / "report.pdf") as pdf:
        cover, author = pdf.pages[0].extract_text(), pdf.metadata.get("Author", "")
    assert "Course: ____" in cover and "Name Role" in cover and author == ""
    for instruction in ("not set", "[report]", "config", "Add "):
        assert instruction not in cover, instruction
    for title in ("1. Part 1: DDP to the goal", "2. Part 2: recursive MPC",
                  "3. Part 3: obstacle avoidance with barrier states"):
        assert title in text
    # The numbers of this run, as summary.json holds them.
    s = json.loads((written / "summary.json").read_text())
    assert f"iterations {s['part1']['iterations']} ({s['part1']['stop']})" in text
    assert f"{s['part2']['mpc']['final_position_error_m'] * 100:.3f} cm" in text


def test_the_videos_are_named_once_in_a_list(tmp_path, parts):
    cfg, ps = parts
    folder = tmp_path / "r"
    for p in ps:
        p.videos = {f"{p.key}.gif": lambda path: path.write_bytes(b"GIF89a")}
    with Run(folder) as run:
        results.write(run, ps, "python -m quadrotor all", as_dict(cfg), close_figures=False)
        run.commit()
    with pdfplumber.open(folder / "report.pdf") as pdf:
        text = "\n".join(p.extract_text() or "" for p in pdf.pages)
    assert text.count("video") == 1 and "is a video of each of these sections:" in text
    listed = text.split("is a video of each of these sections:")[1]
    for title in ("1. Part 1: DDP to the goal", "2. Part 2: recursive MPC",
                  "3. Part 3: obstacle avoidance with barrier states"):
        assert title in listed


def test_the_report_quotes_only_what_summary_json_holds(written):
    summary = json.loads((written / "summary.json").read_text())
    templates = []
    for key in ("part1", "part2", "part3"):
        m = json.loads((written / "report_sections" / f"{key}.json").read_text())
        templates += m["text"] + m["discussion"] + [f["caption"] for f in m["figures"]]
        for t in m["tables"]:
            templates += [t["caption"], *t["header"], *(c for row in t["rows"] for c in row)]
    keys = quoted_keys(templates, summary)
    assert {"part1.iterations", "part2.feedback.diverged_at_s", "part3.variants.0.part1_cost"
            } <= keys
    with pytest.raises(KeyError, match="the report quotes part9.cost"):
        fill("{part9.cost}", summary)


def test_the_cover_has_the_team_and_the_page_size_is_a_setting(tmp_path, parts):
    cfg, ps = parts
    team = ReportConfig(title="Group 7: DDP", course="AE 8803, fall 2026",
                        team=(("Ada Example", "solver and report"), ("Bo Sample", "Robotarium")),
                        page_size="Letter")
    pdf_path = write(tmp_path, cfg, ps, team)
    with pdfplumber.open(pdf_path) as pdf:
        assert {(round(p.width), round(p.height)) for p in pdf.pages} == {(612, 792)}
        cover = pdf.pages[0].extract_text()
        author = pdf.metadata["Author"]
    for words in ("Group 7: DDP", "AE 8803, fall 2026", "Ada Example", "solver and report",
                  "Bo Sample"):
        assert words in cover
    assert author == "Ada Example, Bo Sample" and "Course:" not in cover
    # A later run that sets nothing keeps the cover; one that sets a field replaces it.
    write(tmp_path, cfg, ps[:1], ReportConfig())
    with pdfplumber.open(pdf_path) as pdf:
        assert "Ada Example" in pdf.pages[0].extract_text()


def test_the_quadrotor_video_has_its_frames(tmp_path, parts):
    import imageio.v2 as imageio

    from quadrotor import animation
    cfg, ps = parts
    p1 = ps[0]
    path = animation.animate(tmp_path / "q.mp4", p1.problem.t, p1.plan.X, "plan", "part 1",
                             seconds=2.0, fps=10)
    reader = imageio.get_reader(path)
    frames = [f for f in reader]
    assert len(frames) == 20 and reader.get_meta_data()["fps"] == 10
    assert frames[0].shape[2] == 3 and frames[0].shape[0] % 2 == 0
    # The body moves along the path: the first and last frames differ.
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5
    gif = animation.animate(tmp_path / "q.gif", p1.problem.t, p1.plan.X, "plan", "part 1",
                            seconds=1.0, fps=5)
    assert len(imageio.mimread(gif)) == 5


def test_part3_compares_every_barrier_function(parts):
    cfg, ps = parts
    s = ps[2].summaries["part3"]
    assert {(v.barrier, v.combine) for v in s.variants} == {
        (b, c) for b in ("log", "inverse", "log-ratio") for c in ("product", "each")}
    main = next(v for v in s.variants if (v.barrier, v.combine) == (s.barrier, s.combine))
    assert main.cost == s.cost


def test_part3s_regularization_sentence_is_what_the_solve_did(written):
    """The regularization as it ran (the solver's log, solved here again) and the first
    pass along the guess (here by the numpy recursion, the run used the compiled one)."""
    from core_ddp.backward import backward_pass
    from core_ddp.options import Options
    from core_ddp.rollout import rollout
    from core_ddp.solver import expand
    cfg = config.load(overrides=SHORT)
    prob = part1.build(cfg)
    b = part3.solve_barrier(cfg, prob)
    log = b.result.log
    mu = [r.mu for r in log]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf, y_tolerance=4)
    assert printed(f"reaches {max(mu):.2g}. From there") in text
    # the line search's trials: each accepted iteration down to its step size, a rejected
    # one all of them; those that entered a sphere by the count the test of part 3 checks
    eps = Options().eps
    tried = sum(eps.index(r.eps) + 1 if r.accepted else len(eps) for r in log)
    unsafe = [r for r in log if r.non_finite]
    assert f"the line search tried {tried} step sizes" in text
    if unsafe:
        said = ", ".join(str(r.iteration) for r in unsafe)
        assert (f"{sum(r.non_finite for r in unsafe)} of those rollouts entered a sphere and "
                f"were rejected, in iterations {said}.") in text
    else:
        assert "and no rollout of them entered a sphere" in text
    # the same solve without the rejection, by the clearances of its own path
    u = json.loads((written / "summary.json").read_text())["part3"]["unguarded"]
    inside = min(u["clearance_m"]) < 0
    assert ("on a path that passes through a sphere" in text) == inside
    assert ("on a path outside the spheres" in text) == (not inside)
    rises = [log[i].iteration for i in range(1, len(mu)) if mu[i] > mu[i - 1]]
    if rises:
        said = ", ".join(map(str, rises[:-1])) + (" and " if len(rises) > 1 else "") + \
            str(rises[-1])
        assert f"rises again in iteration{'s' if len(rises) > 1 else ''} {said}," in text
    else:
        assert "It never rises again" in text
    zero = [i for i in range(len(mu)) if not any(mu[i:])]
    assert (f"is zero from iteration {log[zero[0]].iteration} of {len(log)} on" if zero else
            "never returns to zero") in text
    X, U, _ = rollout(b.dynamics, b.z0, prob.U0, compiled=False)
    exp = expand(b.dynamics, b.cost, X, U, "ddp", compiled=False)
    opts = Options(regularization=b.regularization, compiled=False)
    full, gn = (backward_pass(exp, 0.0, opts, second, None, U, np.zeros_like(U))
                for second in (True, False))
    if not full.ok and gn.ok:
        assert f"not positive definite at step {full.failed_at} of {len(U)}." in text
        assert "A Gauss-Newton pass along the same guess goes through" in text
    else:
        assert "A Gauss-Newton pass along the same guess goes through" not in text
    # the first step at its mu and its Q_u = -Q^mu_uu k, by the numpy recursion
    at = backward_pass(exp, log[0].mu, opts, True, None, U, np.zeros_like(U))
    top = log[0].mu / np.linalg.eigvalsh(at.Q_uu - log[0].mu * np.eye(4))[:, -1].max() \
        if at.ok and log[0].mu > 0 and b.regularization == "control" else 0.0
    if top < 10:
        assert "So the first step moves the thrusts little" not in text
        return
    assert f"is {top:.0f} times the largest eigenvalue of" in text         # maths: not text
    assert printed(f"moves the thrusts little: none by more than {np.abs(at.k).max():.2g} N") \
        in text
    Q_u = -np.einsum("tij,tj->ti", at.Q_uu, at.k)
    size = np.linalg.norm(Q_u, axis=1)
    t = int(size.argmax())
    assert printed(f"is largest at step {t}, with a norm of {size[t]:.2g} per N.") in text
    gap = abs(log[0].actual / log[0].expected - 1)
    assert (f"predicted that fall to within {100 * gap:.2f} %" in text) == (gap <= 0.1)
    # k ~ -Q_u / mu: the model's reduction (eq. 13 with eps = 1) is about sum |Q_u|^2 / mu
    model = (size ** 2).sum() / log[0].mu
    assert printed(f"That sum is {model:.2g}.") in text
    assert model == pytest.approx(-(at.dV[0] + at.dV[1]), rel=0.05)
    share = abs(Q_u[t].sum()) / 2 / size[t]
    assert (f"carries only {share:.2%} of it at that step" in text) == (share <= 0.1)


def test_part3s_alpha_table_counts_the_failed_passes_and_rejected_steps(parts, monkeypatch):
    """Table 10's failed backward passes and rejected step sizes (replayed from the solver's
    log) against a count made here: each alpha solved again with the regularization that
    gave its path, the backward passes that fail and the line search's rollouts counted as
    the solver calls them."""
    import core_ddp.solver as solver
    from core_ddp import barrier_problem, solve
    cfg, ps = parts
    s, c = ps[2].summaries["part3"], cfg.part3
    prob = part1.build(cfg)
    count = {"failed": 0, "rows": 0, "widest": 0}
    one, many, roll = solver.backward_pass, solver.backward_agents, solver.rollout

    def backward_pass(*a, **k):
        r = one(*a, **k)
        count["failed"] += not r.ok
        return r

    def backward_agents(*a, **k):
        rs = many(*a, **k)
        count["failed"] += sum(not r.ok for r in rs)
        return rs

    def rollout(dynamics, x0, *a, **k):
        rows = np.shape(x0)[0] if np.ndim(x0) == 2 else 1
        count["rows"] += rows
        count["widest"] = max(count["widest"], rows)
        return roll(dynamics, x0, *a, **k)
    monkeypatch.setattr(solver, "backward_pass", backward_pass)
    monkeypatch.setattr(solver, "backward_agents", backward_agents)
    monkeypatch.setattr(solver, "rollout", rollout)
    for row in s.alphas:
        g, cost, z0 = barrier_problem(prob.dynamics, prob.cost, part3.safety_functions(),
                                      prob.x0, prob.goal, row.alpha, barrier=c.barrier,
                                      combine=c.combine)
        regularization = part3.solve_barrier(replace(cfg, part3=replace(c, alpha=row.alpha)),
                                             prob).regularization
        count.update(failed=0, rows=0, widest=0)
        res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                    max_iter=c.max_iter)
        assert res.iterations == row.iterations
        assert count["failed"] == row.failed_passes, row.alpha
        tried = count["rows"] - 1                                # the first rollout: the guess
        accepted = sum(r.accepted for r in res.log)
        if count["widest"] == 1:                                 # one step size a call
            assert tried - accepted == row.rejected_steps, row.alpha
        else:                  # in batches: the rows after the accepted one are tried too
            assert tried - accepted >= row.rejected_steps, row.alpha


def test_part3s_timing_paragraph_names_the_solves_that_ran_twice(written, parts):
    """The barrier kinds said to have stopped at mu_max and run again: each solved here once
    with part 3's own regularization, the ones that stop at mu_max."""
    from core_ddp import barrier_problem, solve
    cfg, ps = parts
    c = cfg.part3
    prob = part1.build(cfg)
    again = []
    for v in ps[2].summaries["part3"].variants:
        g, cost, z0 = barrier_problem(prob.dynamics, prob.cost, part3.safety_functions(),
                                      prob.x0, prob.goal, c.alpha, barrier=v.barrier,
                                      combine=v.combine)
        res = solve(g, cost, z0, prob.U0, method=c.method, regularization=c.regularization,
                    max_iter=c.max_iter)
        if res.reason.startswith("mu_max"):
            again.append(f"{v.barrier} "
                         f"{'on the product' if v.combine == 'product' else 'per sphere'}")
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    said = "first stopped at the regularization's limit"
    assert (said in text) == bool(again)
    if again:
        names = ", ".join(again[:-1]) + (" and " if len(again) > 1 else "") + again[-1]
        assert f"of {names} in Table" in text


def test_part3s_path_figure_names_overlapping_discs_only_where_they_overlap(written):
    """The caption's sentence on discs that overlap in a flat view, from the sheet's spheres
    written out here: h1 and h3 overlap from the side (x, z), no pair from the top."""
    spheres = [((2.2, 2.2, 1.0), 1.0), ((0.0, -0.2, 0.0), 1.0), ((3.0, 0.0, 0.5), 1.0)]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    for view, axes in (("top", [0, 1]), ("side", [0, 2])):
        overlap = any(np.linalg.norm(np.subtract(a, b)[axes]) < 2.0 < np.linalg.norm(
            np.subtract(a, b)) for i, (a, _) in enumerate(spheres)
            for b, _ in spheres[i + 1:])
        assert (f"In the {view} view the discs of" in text) == overlap, view
    assert "each sphere is drawn as its projection, a disc" in text


def test_no_compare_means_no_variants(parts):
    cfg, _ = parts
    cfg = replace(cfg, part3=replace(cfg.part3, compare=False))
    r = part3.run(cfg, part1.run(cfg), progress=False)
    assert r.summaries["part3"].variants is None
    assert not any("variants" in t for t in r.discussion)


def test_the_pdf_reads_as_prose_and_its_figures_print_at_size(written):
    """Read back from the PDF itself: no template plurals, Python literals or file names in
    the text; every page but the last at least half full; every figure placed at a scale
    where PRINT_STYLE's smallest font prints at 7 pt or more."""
    pdf_path = written / "report.pdf"
    smallest = min(v for k, v in report.PRINT_STYLE.items() if k.endswith("size"))
    with pdfplumber.open(pdf_path) as pdf:
        text = "\n".join(p.extract_text() or "" for p in pdf.pages)
        for page in pdf.pages[:-1]:
            frame_top, frame = 51, page.height - 2 * 51          # the 18 mm margins
            bottom = max(o["bottom"] for o in page.chars + page.images
                         if o["bottom"] < page.height - 40)       # above the footer
            assert (bottom - frame_top) / frame >= 0.5, page.page_number
            for im in page.images:
                natural = im["srcsize"][0] * 72 / report.FIGURE_DPI
                if im["height"] > 80:                              # a figure, not maths
                    assert smallest * im["width"] / natural >= 7.0, (page.page_number, im)
    body = text.rsplit("Appendix A. Parameters", 1)[0]       # the last: the heading, not its
    assert len(body) > 20000                                 # line in the contents
    assert not re.search(r"\w\(s\)", body), re.search(r".{30}\w\(s\).{30}", body)
    assert not re.search(r"\b(True|False|None)\b", body), \
        re.search(r".{30}\b(True|False|None)\b.{30}", body)
    names = re.findall(r"[\w-]+\.(?:png|json|md|npz|mp4|gif|py|toml|csv)\b", text)
    assert not names, names
    assert "$" not in body                                  # every formula typeset
    # one spelling (American, as "regularization"), and no sentence said twice
    for british in ("centre", "metre", "colour", "behaviour", "optimis", "linearis", "penalis",
                    "grey"):
        assert british not in body.lower(), british
    sentences = [s for s in re.split(r"(?<=[.!?])\s+", " ".join(body.split())) if len(s) > 40]
    repeated = {s for s in sentences if sentences.count(s) > 1}
    assert not repeated, repeated


def body_text(pdf, y_tolerance=3) -> str:
    """The pages' text above their footers, joined by spaces: a sentence split by a page
    break reads on as one (y_tolerance 4: a superscript within its line)."""
    return " ".join((p.crop((0, 0, p.width, p.height - 40)).extract_text(
        y_tolerance=y_tolerance) or "").replace("\n", " ") for p in pdf.pages)


def printed(text: str) -> str:
    """text as the PDF reads back: 7.58e+03 printed 7.58×10 with a superscript 3."""
    return SCIENTIFIC.sub(lambda m: f"{m.group(1)}×10{'-' if m.group(2) == '-' else ''}"
                                    f"{m.group(3)}", text)


def test_part1s_convergence_and_gain_sentences_are_what_the_iterates_and_gains_show(written,
                                                                                   parts):
    """The sentences read back from the PDF against the solver's own iterates (costs) and
    the gains saved beside the report, computed here."""
    _, ps = parts
    res = ps[0].plan
    with pdfplumber.open(written / "report.pdf") as pdf:   # a superscript within 4 pt: its line
        text = " ".join((p.extract_text(y_tolerance=4) or "").replace("\n", " ")
                        for p in pdf.pages)
    drops = np.array(res.costs[:-1]) - np.array(res.costs[1:])
    drops = drops[drops > 1e-15 * abs(res.cost)][-4:]
    reductions = ", ".join(f"{d:.3g}" for d in drops)
    assert printed(f"The last iterations lower the cost by {reductions}.") in text
    factors = drops[:-1] / drops[1:]
    said = ", ".join(f"{f:.3g}" for f in factors)
    assert printed(f"Each is {said} times smaller than the one before.") in text
    full = len(res.log) - next(i for i in range(len(res.log))
                               if all(r.eps == 1.0 for r in res.log[i:]))
    if np.all(np.diff(factors) > 0):
        assert "The factors grow, as under a superlinear rate" in text
        assert f"The solve makes only {full} full steps" in text
    else:
        assert "The factors do not grow" in text
    gn = sum(r.gauss_newton for r in res.log)
    assert (f"took {gn} Gauss-Newton pass" if gn else "took no Gauss-Newton pass") in text
    # the plateau: the Gauss-Newton passes after the first, by the iterates and steps
    steps = [(i, r) for i, r in enumerate(res.log) if r.gauss_newton and r.accepted]
    every = np.array(res.costs) - res.cost
    if len(steps) >= 2 and every[steps[0][0] + 1] < 10 * every[steps[-1][0] + 1]:
        assert printed(f"lower the gap only from {every[steps[0][0] + 1]:.2g} to "
                       f"{every[steps[-1][0] + 1]:.2g} (iterations {steps[1][1].iteration} to "
                       f"{steps[-1][1].iteration}). Their line search cuts the steps to as "
                       f"little as") in text
        assert f"= {min(r.eps for _, r in steps[1:]):g}. Without" in text
        share = [r.actual / r.expected for _, r in steps[1:]]
        assert (f"the cost fell by only {100 * min(share):.0f} % to {100 * max(share):.0f} % of "
                f"what the model expected") in text
    else:
        assert "The Gauss-Newton passes after the first" not in text
    with np.load(written / "trajectory_part1.npz") as z:
        t, K = z["t"][:-1], z["K"]
    groups = {"position": slice(0, 3), "velocity": slice(3, 6), "euler": slice(6, 9),
              "rates": slice(9, 12)}
    norm = {g: np.sqrt((K[:, :, c] ** 2).sum(axis=(1, 2))) for g, c in groups.items()}
    when = {g: t[np.argmax(v > 2 * np.median(v[: len(v) // 2]))] for g, v in norm.items()}
    doubled, first = min(when.values()), min(when, key=when.get)
    names = {"position": "position", "velocity": "velocity", "euler": "Euler angles",
             "rates": "body rates"}
    peaks = sorted(t[np.argmax(v)] for v in norm.values())
    share = {g: f"{100 * v[-1] / v.max():.2g}%" if 0 < v[-1] / v.max() < 0.01 else
             f"{v[-1] / v.max():.0%}" for g, v in norm.items()}

    def pair(a, b):                       # a pair at one share is said once
        return share[a] if share[a] == share[b] else f"{share[a]} and {share[b]}"
    end = {g: v[-1] / v.max() for g, v in norm.items()}
    top = "at their peaks" if min(end["velocity"], end["rates"]) >= 0.995 else \
        f"at {pair('velocity', 'rates')} of their peaks"
    low = "near zero" if max(end["position"], end["euler"]) < 0.01 else \
        f"at {pair('position', 'euler')}"
    assert (f"gains on {names[first]} are the first to double, at {doubled:.1f} s, and the "
            f"last group doubles at {max(when.values()):.1f} s. All peak between "
            f"{peaks[0]:.2f} and {peaks[-1]:.2f} s. At the last step the gains on velocity and "
            f"body rates are {top}, and those on position and Euler angles {low}") in text
    # The angles' gain is small because, at the last step, f_u^T W_N f_x has no angle
    # columns: R e3 turns at right angles to itself, and W_N weighs the velocities alike.
    # Central differences of the model's step at the plan's last state and thrust:
    said = "that turn does not change the terminal cost to first order" in text
    cfg = config.load(overrides=SHORT)
    Qf = np.diag(cfg.part1.Qf)
    assert said == (0 < norm["euler"][-1] / norm["euler"].max() < 0.01
                    and len(set(cfg.part1.Qf[3:6])) == 1)
    if said:
        with np.load(written / "trajectory_part1.npz") as z:
            x, u = z["X"][-2], z["U"][-1]
        f = part1.build(cfg).dynamics.f

        def d(v, i, h=1e-6):
            e = np.zeros_like(v)
            e[i] = h
            return e
        fx = np.stack([(f((x + d(x, i))[None], u[None])[0] - f((x - d(x, i))[None], u[None])[0])
                       / 2e-6 for i in range(12)], axis=1)
        fu = np.stack([(f(x[None], (u + d(u, i))[None])[0] - f(x[None], (u - d(u, i))[None])[0])
                       / 2e-6 for i in range(4)], axis=1)
        G = fu.T @ Qf @ fx
        assert np.abs(G[:, 6:9]).max() < 1e-6 * np.abs(G[:, 3:6]).max()


def test_part1s_weight_sweep_is_what_its_solves_did(written, parts):
    """The weight sweep's first row is the main solve: its effort plus the terminal cost of
    the saved plan is J; a stronger W_N ends no farther from the goal, a weaker no nearer;
    a running weight on the position tilts the plan earlier; the sentence quotes the rows."""
    cfg, _ = parts
    s = json.loads((written / "summary.json").read_text())["part1"]
    rows = s["weights"]
    with np.load(written / "trajectory_part1.npz") as z:
        x_N = z["X"][-1]
    goal = np.zeros(12)
    goal[:3] = cfg.part1.goal
    e = x_N - goal
    assert rows[0]["effort"] + 0.5 * e @ (np.array(cfg.part1.Qf) * e) == \
        pytest.approx(s["cost"], rel=1e-9)
    err = [r["final_position_error_m"] for r in rows]
    assert err[2] <= err[0] <= err[1]
    assert rows[3]["tilted_from_s"] < rows[0]["tilted_from_s"]
    assert rows[3]["effort"] > rows[0]["effort"] and rows[4]["effort"] > rows[3]["effort"]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    assert (f"A tenth of ends {err[1] / err[0]:.0f} times as far from the goal, for "
            f"{abs(rows[1]['effort'] / rows[0]['effort'] - 1):.1%}") in text
    assert f"Ten times ends {err[0] / err[2]:.0f} times nearer, for" in text
    assert (f"effort is {rows[3]['effort'] / rows[0]['effort']:.1f} times that of part 1's "
            f"weights. With it is {rows[4]['effort'] / rows[0]['effort']:.0f} times") in text


def test_part1s_late_manoeuvre_is_what_the_plan_does(written):
    """The sideways manoeuvre's sentence, from the saved plan with the thrust's tilt written
    out here (b = R e3 has vertical part cos(phi) cos(theta), the sheet's R with its typo
    fixed or not) and the sheet's mass and gravity."""
    with np.load(written / "trajectory_part1.npz") as z:
        t, X, U = z["t"][:-1], z["X"][:-1], z["U"]
    excess = U.sum(axis=1) - 0.5 * 9.81
    tilt = np.degrees(np.arccos(np.cos(X[:, 6]) * np.cos(X[:, 7])))
    i = np.flatnonzero(np.sign(excess[:-1]) != np.sign(excess[1:]))
    tilted = t[np.argmax(tilt > part1.TILT_SAID_DEG)]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    said = "Most of the plan's tilting comes late"
    expected = (i.size > 0 and excess[0] > 0 and excess[-1] < 0 and tilt.max() > 5
                and tilted >= 4.0)
    assert (said in text) == expected
    if not expected:
        return
    cross = t[i[0]] + (t[1] - t[0]) * excess[i[0]] / (excess[i[0]] - excess[i[0] + 1])
    spread = U.max(axis=1) - U.min(axis=1)
    for number in (f"until {tilted:.2f} s. On that small tilt",
                   f"The largest tilt, {tilt.max():.1f} degrees, comes at "
                   f"{t[np.argmax(tilt)]:.2f} s",
                   f"from {excess[0]:.3f} N above the weight at the start to {-excess[-1]:.3f} "
                   f"N below it at the end", f"weight at {cross:.2f} s",
                   f"part by up to {spread[t >= t[-1] + t[1] - part1.LAST_S].max():.3f} N, "
                   f"to level the body", f"In the first half they part by at most "
                   f"{spread[t < t[-1] / 2].max():.3f} N"):
        assert number in text, number
    line = np.polyval(np.polyfit(t, excess, 1), t)
    linear = np.abs(excess - line).max() <= 0.02 * (excess[0] - excess[-1])
    assert ("collective thrust falls linearly" in text) == linear


def test_part2s_goal_aimed_mpc_sentence_is_its_run(written):
    """The MPC aimed at the goal against the one aimed at the plan: its numbers, and its
    distance from the plan recomputed from the saved closed loop."""
    s = json.loads((written / "summary.json").read_text())["part2"]
    g, m = s["mpc_goal"], s["mpc"]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    said = "Aimed at the goal instead, the MPC takes its window to"
    assert (said in text) == (g["diverged_at_s"] is None and m["diverged_at_s"] is None)
    if said not in text:
        return
    assert f"the same MPC ends {100 * g['final_position_error_m']:.3f} cm from the goal" in text
    warm_p50 = s["spread"]["step_time_p50_ms"]["median"] if s.get("spread") else \
        m["step_time_ms"]["p50"]                    # the draws' median, robust to one run
    assert f"It takes {g['step_time_ms']['p50']:.2f} ms per re-plan at the median, " \
           f"{g['step_time_ms']['p50'] / warm_p50:.1f} times the window" in text
    budget = 1e3 * SHORT["model"]["dt"]            # ms: one step of the plant
    assert (f"over the {budget:g} ms budget" in text) == (g["step_time_ms"]["max"] > budget)
    r = s["mpc_rk4_plant"]                      # and the plant stepped by RK4
    twice = r["final_position_error_m"] <= 2 * m["final_position_error_m"]
    assert (f"the same offset-free MPC ends {100 * r['final_position_error_m']:.3f} cm from "
            f"the goal, {r['final_position_error_m'] / m['final_position_error_m']:.2f} times "
            "its miss on the Euler plant.") in text
    assert ("The estimate takes up the discretization's error" in text) == twice
    with np.load(written / "trajectory_part2.npz") as z:
        X, P = z["X_mpc_goal"], z["X_plan"]
    far = np.linalg.norm(X[:, :3] - P[: len(X), :3], axis=1).max()
    assert printed(f"It strays up to {100 * far:.3g} cm from the part-1 plan") in text


def test_part3s_barrier_comparison_is_what_the_variants_cost(written):
    """The comparison of barrier functions against the variants' part-1 costs in
    summary.json: the log barrier's cost far above (tenfold) the others' where it says
    so, and one state per sphere costing more than one on the product for every function."""
    v = json.loads((written / "summary.json").read_text())["part3"]["variants"]
    cost = {(r["barrier"], r["combine"]): r["part1_cost"] for r in v if r["converged"]}
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    log = [c for (b, _), c in cost.items() if b == "log"]
    rest = [c for (b, _), c in cost.items() if b != "log"]
    assert ("part 1's cost of its path is far higher" in text) == \
        (bool(log and rest) and min(log) > 10 * max(rest))
    kinds = {b for b, _ in cost if (b, "each") in cost and (b, "product") in cost}
    every = bool(kinds) and all(cost[(b, "each")] > cost[(b, "product")] for b in kinds)
    assert ("With every barrier function, that costs more by part 1's cost" in text) == every


def test_part2s_residual_noise_is_the_velocity_noise_differenced(written, parts):
    """The estimator's residual noise: two independent velocity measurements of standard
    deviation sigma_v, differenced over one step, have sqrt(2) sigma_v / dt; the forgetting
    factor's memory 1 / (1 - gamma), as the report says them."""
    cfg, _ = parts
    sigma = np.std(np.diff(np.random.default_rng(0).normal(0.0, cfg.part2.noise_std[1],
                                                           200_000))) / cfg.model.dt
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    said = re.search(r"a standard deviation of about (\d+\.\d+) m/s", text)
    assert said and float(said.group(1)) == pytest.approx(sigma, abs=0.005 + 0.01 * sigma)
    assert f"over about {1 / (1 - cfg.part2.estimator_forgetting):.0f} steps" in text


def test_part2s_fast_replans_are_the_shrunk_windows(written):
    """The sentence on Fig. 11's fast re-plans, from the saved re-plan times: those of the
    last H steps faster than every one before."""
    with np.load(written / "trajectory_part2.npz") as z:
        ms = 1e3 * z["mpc_step_time_s"]
    start = len(ms) - SHORT["part2"]["horizon"]
    fast = [t for t in range(start, len(ms)) if ms[t] < ms[:start].min()]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    said = "The fast re-plans at the left of"
    assert (said in text) == (len(fast) >= 5)
    if len(fast) >= 5:
        rest = np.delete(ms, fast)
        assert (f"The window starts to shrink at step {start}. From that step on, {len(fast)} "
                f"re-plans are faster than every re-plan before step {start}. They come from step "
                f"{fast[0]} on, where the window has at most {len(ms) - fast[0]} steps. They "
                f"take {np.median(ms[fast]):.2f} ms at the median, against "
                f"{np.median(rest):.2f} ms") in text


def test_part2s_fixed_replan_time_is_the_line_through_the_shrinking_windows(written):
    """The fixed part of a re-plan's time and its part per window step, a least-squares line
    through the saved times of the last H re-plans against their windows (H down to 1); and
    what that line gives the trade-off's windows, against the trade-off's own medians in
    summary.json."""
    H = SHORT["part2"]["horizon"]
    with np.load(written / "trajectory_part2.npz") as z:
        ms = 1e3 * z["mpc_step_time_s"]
    N = len(ms)
    lengths = np.arange(H, 0, -1)                    # the windows of steps N - H .. N - 1
    A = np.stack([np.ones(H), lengths], axis=1)
    fixed, per_step = np.linalg.lstsq(A, ms[N - H:], rcond=None)[0]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    said = "Over the last H steps, a line through the re-plan times"
    assert (said in text) == ("The fast re-plans at the left of" in text)
    if said not in text:
        return
    assert (f"gives {fixed:.2f} ms per re-plan plus {1e3 * per_step:.1f} µs per step of the "
            f"window. So most of a re-plan's time "
            + ("does not depend on" if fixed > 0.5 * (fixed + per_step * H) else "grows with")
            + " its window.") in text
    s = json.loads((written / "summary.json").read_text())["part2"]
    rows = [r for r in s["tradeoff"] if r["iterations"] == s["iterations"]]
    line = {r["horizon"]: np.median(fixed + per_step * np.minimum(r["horizon"],
                                                                  N - np.arange(N)))
            for r in rows}
    lo, hi = min(line), max(line)
    off = max(abs(r["step_p50_ms"] - line[r["horizon"]]) for r in rows)
    assert (f"takes {line[lo]:.2f} ms at the median over a window of {lo} steps, and "
            f"{line[hi]:.2f} ms over {hi} steps") in text
    assert f"are off that line by up to {off:.2f} ms" in text


def test_part2s_start_up_thrusts_are_the_runs(written, parts):
    """The jump after the first step, from the saved thrusts of the offset-free MPC."""
    cfg, _ = parts
    with np.load(written / "trajectory_part2.npz") as z:
        U = z["U_mpc"]
    n = int(round(part2.START_S / cfg.model.dt))
    first, after = U[0].mean(), U[1: n + 1].mean()
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    hover, plant = 0.5 * 9.81 / 4, 0.5 * cfg.part2.mass_scale * 9.81 / 4
    said = f"Its thrusts average {first:.3f} N, near the model's hover thrust"
    assert (said in text) == (abs(first - hover) <= abs(after - hover)
                              and abs(after / plant - 1) <= 0.05)
    if said in text:
        assert (f"the thrusts average {after:.3f} N, near the plant's hover thrust of "
                f"{plant:.4f}") in text


def test_part2s_lean_into_the_wind_is_the_tilt_the_trajectories_show(written, parts):
    """The MPC's lean off the plan, from the saved trajectories with the sheet's thrust
    direction written out here, against the tilt that holds the wind on the plant."""
    cfg, _ = parts
    with np.load(written / "trajectory_part2.npz") as z:
        t, X, P = z["t"], z["X_mpc"], z["X_plan"]

    def b(Y):               # R e3: the thrust direction of eq. 6, the sheet's typo fixed
        f, q, s = Y[:, 6], Y[:, 7], Y[:, 8]
        return np.stack([np.cos(f) * np.sin(q) * np.cos(s) + np.sin(f) * np.sin(s),
                         np.cos(f) * np.sin(q) * np.sin(s) - np.sin(f) * np.cos(s),
                         np.cos(f) * np.cos(q)], axis=1)
    n = min(len(X), len(P))
    angle = np.arccos(np.clip((b(X[:n]) * b(P[:n])).sum(axis=1), -1, 1))
    held = np.median(angle[(t[:n] >= part2.LEAN_HELD_S[0]) & (t[:n] <= part2.LEAN_HELD_S[1])])
    c = cfg.part2
    needed = np.arctan(np.hypot(*c.wind[:2]) / (0.5 * c.mass_scale * 9.81))
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    said = f"its thrust leans {held:.3f} rad from the plan's, about the {needed:.3f} rad"
    assert (said in text) == (abs(held / needed - 1) <= 0.25), said
    if said in text:
        peak = angle[t[:n] <= part2.LEAN_START_S].max()
        assert f"overshooting to {peak:.3f} rad" in text


def test_part2s_budget_and_the_plants_mass_are_the_settings(written, parts):
    """The real-time budget is one step of the plant; the plant's mass and wind are said
    once, where the plant is described, as the settings give them."""
    cfg, _ = parts
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    budget = 1e3 * SHORT["model"]["dt"]            # ms: one step of the plant
    assert f"against a real-time budget of {budget:g} ms for one step" in text
    c = cfg.part2
    said = f"Its mass is {c.mass_scale} times the model's, and a constant wind of"
    assert said in text
    body = text[:text.rindex("Appendix A. Parameters")]      # the parameters' table apart
    assert body.count(f"{c.mass_scale} times the") == 1
    wind = f"({', '.join(f'{w:g}' for w in c.wind)}) N"
    assert body.count(wind) == 1, wind


def test_part2s_paths_caption_says_which_runs_lie_on_the_plan(written):
    """Fig. 6's caption says the LQR and offset-free MPC runs lie on the plan's band only
    when the saved paths stay within 2 % of the plan's extent from it."""
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    with np.load(written / "trajectory_part2.npz") as z:
        P = z["X_plan"][:, :3]
        runs = [z[f"X_{k}"][:, :3] for k in ("tracking_lqr", "mpc", "mpc_nominal")]
    scale = max(P[:, i].max() - P[:, i].min() for i in range(3))
    on = all(len(Y) == len(P) and np.isfinite(Y).all()
             and np.sqrt(((Y - P) ** 2).sum(axis=1)).max() <= 0.02 * scale for Y in runs)
    said = "The LQR run and the offset-free MPC runs lie on the plan's band"
    assert (said in text) == on


def test_part3s_rise_above_the_goal_is_what_the_path_does(written):
    """The barrier-state path's highest y and the sphere it goes around then, from the
    saved path and the sheet's spheres written out here."""
    with np.load(written / "trajectory_part3.npz") as z:
        t, X = z["t"], z["X"]
    k = int(np.argmax(X[:, 1]))
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    if X[k, 1] <= 3.0 + 0.05:
        assert "Its y rises to" not in text
        return
    spheres = [((2.2, 2.2, 1.0), 1.0), ((0.0, -0.2, 0.0), 1.0), ((3.0, 0.0, 0.5), 1.0)]
    near = int(np.argmin([np.linalg.norm(X[k, :3] - c) - r for c, r in spheres]))
    closest = t[np.argmin(np.linalg.norm(X[:, :3] - spheres[near][0], axis=1))]
    said = f"Its y rises to {X[k, 1]:.2f} m at {t[k]:.2f} s, above the goal's"
    assert (said in text) == (abs(closest - t[k]) <= 0.5), said
    if said in text:
        assert f"to which it comes closest at {closest:.2f} s" in text


def test_every_time_the_prose_states_is_a_time_summary_json_holds(written):
    """Each "n ms" and "n s" of the report's text (before the appendices), read back from
    the PDF, is a value of summary.json (in seconds, or in ms for its *_ms entries) at the
    precision printed: no timing claim that the results do not hold."""
    summary = json.loads((written / "summary.json").read_text())
    seconds, millis = [], []

    def walk(v, key=""):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, k if not key.endswith("_ms") else key)
        elif isinstance(v, list):
            for x in v:
                walk(x, key)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            (millis if key.endswith("_ms") else seconds).append(float(v))
    walk(summary)
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    body = text.split("Contents", 1)[1].rsplit("Appendix A. Parameters", 1)[0]
    # a table's columns read line by line: "Figures 6 to 12" beside a cell's last "ms."
    body = re.sub(r"\b(Figures?|Tables?) \d+((, | and | to )\d+)*", "(a reference)", body)
    claims = re.findall(r"(?<![\w.])(\d+(?:\.(\d+))?) (ms|s)\b", body)
    assert len(claims) >= 10
    for number, decimals, unit in claims:
        d = len(decimals)
        candidates = [1e3 * v for v in seconds] + millis if unit == "ms" else seconds
        assert any(f"{v:.{d}f}" == number for v in candidates), f"{number} {unit}"


def test_every_figure_is_cited_in_the_text(written):
    """Each figure's number, read back from the PDF, appears in the text besides its own
    caption ("Figure n", or within "Figures a and n", "Figures a to n")."""
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    body = text.split("Contents", 1)[1]
    numbers = re.findall(r"Figure (\d+): ", body)
    assert len(numbers) >= 10
    for n in numbers:
        cited = re.findall(rf"Figures? (?:\d+(?:,| and| to) )*{n}\b(?!:)", body)
        assert cited, f"Figure {n} is not cited"


def test_equations_are_numbered_in_order_and_every_work_cited_is_listed(written):
    """Read back from the PDF: the displayed equations (counted in the section manifests)
    carry the numbers 1, 2, ... in reading order, every equation the prose cites exists,
    and the References list holds exactly the works the prose cites, numbered in the order
    of their first citation."""
    manifests = [json.loads(p.read_text()) for p in
                 sorted((written / "report_sections").glob("part*.json"))]
    displayed = sum(t.strip().startswith("$$") for m in manifests
                    for t in m["text"] + m["discussion"])
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = "\n".join(p.extract_text() or "" for p in pdf.pages)
    body, _, rest = text.partition("\nReferences\n")
    body = body.split("\nContents\n", 1)[-1]
    listed = re.findall(r"^\[(\d+)\] ", rest.split("Appendix A. Parameters")[0], re.M)
    numbers = [int(n) for n in re.findall(r"^\((\d+)\)$", body, re.M)]   # alone on a line
    assert displayed >= 15 and numbers == list(range(1, displayed + 1))
    assert "[#" not in text and "[@" not in text
    cited = [int(n) for n in re.findall(r"\[(\d+)\]", body)]
    assert listed == [str(i) for i in range(1, len(listed) + 1)] and len(listed) >= 4
    assert sorted(set(cited)) == list(range(1, len(listed) + 1))
    first = list(dict.fromkeys(cited))
    assert first == sorted(first)                      # numbered by first citation
    for ref in re.findall(r"(?:update|from|search) \((\d+)\)", body):
        assert 1 <= int(ref) <= displayed


def test_the_conclusion_maps_each_task_to_the_tables_and_figures_of_its_section(written):
    """The Conclusion's last column, read back from the PDF, against the section manifests'
    own counts of tables and figures: Section i; Tables a to b; Figures c to d."""
    manifests = [json.loads(p.read_text()) for p in
                 sorted((written / "report_sections").glob("part*.json"))]
    with pdfplumber.open(written / "report.pdf") as pdf:
        page = next(p for p in pdf.pages
                    if re.search(r"(^|\n)Conclusion\n", p.extract_text() or ""))
        rows = [[" ".join((c or "").split()) for c in row] for t in page.extract_tables()
                if t and t[0][0] == "task" for row in t[1:]]
    shown = [row[2] for row in rows]
    assert [row[0][:3] for row in rows] == [f"{i}. " for i in range(1, len(manifests) + 1)]
    tables = figures = 0
    for i, m in enumerate(manifests, 1):
        nt, nf = len(m["tables"]), len(m["figures"])

        def span(what, a, n):
            return (f"{what}s {a + 1} to {a + n}" if n > 2 else
                    f"{what}s {a + 1} and {a + 2}" if n == 2 else f"{what} {a + 1}")
        assert shown[i - 1] == (f"Section {i}; {span('Table', tables, nt)}; "
                                f"{span('Figure', figures, nf)}")
        tables, figures = tables + nt, figures + nf


def test_the_mpc_figure_carries_its_spread_over_the_seeds(parts):
    """The distances figure of part 2 shades the offset-free MPC's range over the seeds:
    the closed loops saved beside it, whose final errors give the spread table's mean and
    worst (recomputed here), drawn as one band per panel."""
    from matplotlib.collections import PolyCollection
    cfg, ps = parts
    p2 = ps[1]
    s = p2.summaries["part2"].spread
    X = p2.arrays["trajectory_part2.npz"]["X_mpc_seeds"]
    assert X.shape[0] == s.count == cfg.part2.seeds
    errors = np.linalg.norm(X[:, -1, :3] - ps[0].problem.goal[:3], axis=1)
    assert errors.mean() == pytest.approx(s.final_position_error_m["mean"], rel=1e-12)
    assert errors.max() == pytest.approx(s.final_position_error_m["max"], rel=1e-12)
    name, fig, caption = next(f for f in p2.figures if f[0] == "part2_tracking_error")
    assert "range of the offset-free MPC over {part2.spread.count:#seed}" in caption
    bands = [c for ax in fig.axes for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2


def test_work_beyond_the_sheet_is_an_appendix_after_the_conclusion(tmp_path, parts):
    """A section marked appendix is lettered after the Conclusion and the References, its
    answer kept out of the Conclusion, the standard appendices lettered on after it."""
    cfg, ps = parts
    extra = results.PartResult("beyond", "Beyond the sheet", {}, text=[
        "This paragraph stands for work the course sheet does not ask for."],
        answers=[("beyond", "not an item of the sheet")], position=5, appendix=True)
    write(tmp_path, cfg, ps + [extra])
    with pdfplumber.open(tmp_path / "report.pdf") as pdf:
        text = "\n".join(p.extract_text() or "" for p in pdf.pages[1:])   # past the contents
    order = [text.index(h) for h in ("\nConclusion\n", "\nReferences\n",
                                     "\nAppendix A. Beyond the sheet\n",
                                     "\nAppendix B. Parameters\n")]
    assert order == sorted(order)
    assert "work the course sheet does not ask for" in text[order[2]:order[3]]
    assert "not an item of the sheet" not in text


def test_appendix_a_lists_the_parameters_as_summary_json_holds_them(written):
    """Appendix A read back from the PDF: the model's parameters, the step and the MPC
    window as summary.json holds them (the model's own values, quoted)."""
    s = json.loads((written / "summary.json").read_text())
    p = s["part1"]["problem"]["params"]
    with pdfplumber.open(written / "report.pdf") as pdf:
        rows = {}
        for page in pdf.pages:                      # the table repeats its header row
            for t in page.extract_tables():
                if t and t[0][0] == "symbol":
                    for row in t[1:]:
                        if len(row) == 4 and row[1]:
                            rows[" ".join(row[1].split())] = " ".join((row[2] or "").split())
    assert rows["mass"] == f"{p['m']:g}" and rows["rotor arm"] == f"{p['l']:g}"
    assert rows["moments of inertia"] == ", ".join(f"{p[k]:g}" for k in ("Ixx", "Iyy", "Izz"))
    assert rows["time step"] == f"{s['part1']['problem']['dt']:g}"
    assert rows["MPC window"] == str(s["part2"]["horizon"])


def test_part2s_headline_replan_time_is_the_seeds_median_and_range(written):
    """The re-plan time the discussion leads with: the median over the seeds of each seed's
    median, with their range, as summary.json holds them; the run of the figures quoted
    after them as one sample, and the spread table's median column."""
    s = json.loads((written / "summary.json").read_text())["part2"]
    t = s["spread"]["step_time_p50_ms"]
    assert t["min"] <= t["median"] <= t["max"] and t["min"] <= t["mean"] <= t["max"]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    n = s["spread"]["count"]
    assert (f"Over {n} draws of the noise, a re-plan takes {t['median']:.2f} ms at the median, "
            f"the median of the draws' own medians. Those range from {t['min']:.2f} to "
            f"{t['max']:.2f} ms") in text
    assert "The run of the figures is one sample, timed on its own (Figure" in text
    assert "timed on its own. Its re-plans take" not in text      # its median: Table 8
    assert f"{t['median']:.3f} ms" in text and f"{t['min']:.3f} ms" in text   # the table


def test_part1s_reference_flight_sentence_follows_the_rk4_gap(written):
    """The finer RK4 flight is said to stand for the continuous dynamics only where RK4 at
    dt and at dt / 10 agree to a hundredth of Euler's deviation (Table 5's rows)."""
    rows = {r["integrator"]: r for r in
            json.loads((written / "summary.json").read_text())["part1"]["integrators"]}
    close = rows["rk4"]["flown_deviation_m"] < 0.01 * rows["euler"]["flown_deviation_m"]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    assert ("So RK4 at the finer step matches the continuous dynamics to within far less "
            "than explicit Euler's plan strays." in text) == close
    assert "as close to the continuous dynamics as these plans need" not in text


def test_part3s_clearance_figure_labels_the_part1_paths_entries_into_the_spheres(parts):
    """Fig. 14 labels each closest approach inside a sphere with its clearance: for the
    part-1 path, the negative ones of part3.part1_clearance_m, read from the figure."""
    cfg, ps = parts
    s = ps[2].summaries["part3"]
    name, fig, caption = next(f for f in ps[2].figures if f[0] == "part3_safety")
    labels = [[t.get_text() for t in ax.texts] for ax in fig.axes[:3]]
    for said, c in zip(labels, s.part1_clearance_m):
        if c < -5e-4:
            assert f"{c:.3f} m" in said, (said, c)
    every = [t for panel in labels for t in panel]
    assert all(float(t.split()[0]) < 0 for t in every), every      # only those inside


def test_the_robotarium_tables_and_captions_say_no_sentence_twice():
    """The repeated-sentence check of the PDF reads only the quadrotor's sections; the
    one-robot and the fleet sections share table code, so their captions and the fleet's
    text are read here, filled as the report fills them: no sentence in two places."""
    from types import SimpleNamespace

    from robotarium_app.local import report as rr
    run = SimpleNamespace(plan_iterations=3, min_obstacle_clearance_m=0.2, time_to_goals_s=1.0,
                          safety_layer=None)
    strings = []
    for key, M in (("robotarium", 1), ("fleet", 20)):
        t = rr.table(key, M, {"ff": run, "ffb": run})
        strings += [t.caption, *t.header]
        cfg = SimpleNamespace(fleet=SimpleNamespace(margin=0.2))
        strings += list(rr.captions(key, M, cfg, 0.033, ("ff", "ffb")).values())
        strings += rr.text(M, "consensus", runs=("ff", "ffb", "return")) + rr.discussion(
            M, ("ff", "ffb", "return", "swap", "swap_certificates"))
    sentences = [s for s in re.split(r"(?<=[.!?])\s+", " ".join(" ".join(strings).split()))
                 if len(s) > 40]
    repeated = {s for s in sentences if sentences.count(s) > 1}
    assert not repeated, repeated


def test_part2s_cold_start_run_to_convergence_is_its_run(written):
    """The warm/cold paragraph's cold start run to convergence: its iterations per re-plan
    (median, largest) within the limit, its final error and its median re-plan time against
    the warm one-iteration MPC's, as summary.json holds them."""
    s = json.loads((written / "summary.json").read_text())["part2"]
    full, warm = s["mpc_cold_converged"], s["mpc"]
    assert full["iterations"]["max"] <= s["cold_iterations"]
    assert warm["iterations"]["max"] == s["iterations"]
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    its = full["iterations"]
    assert (f"in a median of {its['p50']:.3g} "
            f"{'iteration' if its['p50'] == 1 else 'iterations'} and at most {its['max']}."
            ) in text
    if full["diverged_at_s"] is None:
        assert (f"This MPC ends {100 * full['final_position_error_m']:.3f} cm from the goal"
                in text)
    warm_p50 = s["spread"]["step_time_p50_ms"]["median"] if s.get("spread") else \
        warm["step_time_ms"]["p50"]                 # the draws' median, robust to one run
    ratio = full["step_time_ms"]["p50"] / warm_p50
    assert (f"Its re-plans take {full['step_time_ms']['p50']:.2f} ms at the median, "
            f"{ratio:.1f} times as long as a warm re-plan of one iteration") in text
    assert (f"median {its['p50']:.3g}, largest {its['max']}" in text)


def test_part3s_penalty_rule_quotes_the_constrained_solvers_own_constants(written):
    """The augmented-Lagrangian schedule the text states (start, factor, progress share,
    tolerance, outer limit) is the one the constrained solves ran with: the solver's
    defaults, as summary.json holds them."""
    from core_ddp.options import ALOptions
    s = json.loads((written / "summary.json").read_text())["part3"]
    if "routes" not in s:
        return
    o, al = s["constrained_options"], ALOptions()
    assert o == {k: getattr(al, k) for k in part3.AL_QUOTED}
    with pdfplumber.open(written / "report.pdf") as pdf:
        text = body_text(pdf)
    assert (f"The solver's defaults set = {o['rho_init']:g}, = {o['rho_factor']:g}, = "
            f"{o['progress']:g} and = ") in text
    assert f"or after {o['max_outer']} solves." in text
