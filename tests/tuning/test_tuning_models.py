"""The tuner's pure parts: the polynomial fit, the timing models, the Pareto front, the real-time filter, the
accuracy model and its mutual information, the sampling space and shards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from semmap.errors import ConfigError
from semmap.tuning.accuracy import AccuracySample, conditional_mi, fit_accuracy, mean_se
from semmap.tuning.density import density, fit_density
from semmap.tuning.pareto import pareto_front, realtime
from semmap.tuning.polynomial import FitError, fit_polynomial, full_terms, rmse
from semmap.tuning.space import (MIN_AREA, Setting, accuracy_setting, candidate_settings, cells, check_setting,
                                 parse_shard, shard_indices, timing_setting)
from semmap.tuning.timing import (CRF_TERMS, TimingSample, fit_timing, is_heldout, min_timing_samples,
                                  net_terms)


def test_polynomial_fit_recovers_a_known_polynomial_from_noisy_samples():
    rng = np.random.default_rng(1)
    terms = full_terms(2, 2)
    truth = np.array([30.0, -12.0, 45.0, 8.0, 20.0, -5.0, 1.5, 3.0, 2.0])
    x = rng.integers(1, 6, 200).astype(float)
    y = rng.uniform(MIN_AREA, 1.0, 200)
    A = np.stack([x ** i * y ** j for i, j in terms], axis=1)
    z_clean = A @ truth
    noise = 0.5
    z = z_clean + rng.normal(0, noise, 200)
    fit = fit_polynomial(x, y, z, terms, "I", "rc")
    # the fitted surface is within the noise of the true one everywhere on the sampled range, and its residual
    # is the noise's size
    xs, ys = np.meshgrid(np.arange(1, 6), np.linspace(MIN_AREA, 1, 11))
    err = fit(xs.ravel(), ys.ravel()) - (np.stack([xs.ravel() ** i * ys.ravel() ** j for i, j in terms], 1) @ truth)
    assert np.abs(err).max() < 1.0
    assert rmse(fit(x, y), z) == pytest.approx(noise, rel=0.15)
    # with little noise the coefficients themselves come back (1, rc and rc^2 are nearly collinear on
    # [0.469, 1], so noise moves them much more than it moves the surface)
    precise = fit_polynomial(x, y, z_clean + rng.normal(0, 0.001, 200), terms, "I", "rc")
    assert np.allclose(precise.coef, truth, atol=0.1)
    assert set(fit.coefficients()) == {"1", "rc", "rc^2", "I", "I rc", "I rc^2", "I^2", "I^2 rc", "I^2 rc^2"}


def test_robust_polynomial_fit_ignores_disturbed_samples():
    rng = np.random.default_rng(2)
    terms = full_terms(1, 2)
    w = np.array([0.5, 1.0] * 15)
    rc = rng.uniform(MIN_AREA, 1.0, 30)
    clean = 4 + 30 * w * rc ** 2 + 6 * rc
    z = clean + rng.normal(0, 0.2, 30)
    z[[3, 11, 20]] *= 2.0  # three timings taken while another process held the core
    robust = fit_polynomial(w, rc, z, terms, robust=True)
    plain = fit_polynomial(w, rc, z, terms)
    assert np.abs(robust(w, rc) - clean).max() < 1.0
    assert np.abs(plain(w, rc) - clean).max() > 3.0
    exact = fit_polynomial(w, rc, clean, terms, robust=True)  # clean data: the plain least-squares answer
    assert np.allclose(exact.coef, fit_polynomial(w, rc, clean, terms).coef)


def test_polynomial_fit_refuses_too_few_or_degenerate_samples():
    with pytest.raises(FitError, match="8 samples cannot fit 9"):
        fit_polynomial(np.arange(8), np.arange(8), np.arange(8), full_terms(2, 2))
    x = np.array([0.5, 1.0] * 10)  # two values of w cannot carry w^2 as well as w and 1
    y = np.linspace(0.5, 1.0, 20)
    with pytest.raises(FitError, match="span only"):
        fit_polynomial(x, y, y, full_terms(2, 2), "w", "rc")
    fit_polynomial(x, y, y, net_terms([0.5, 1.0]), "w", "rc")  # w^i, i <= 1: fine


def timing_samples(n, widths, net, crf, noise=0.0, seed=0, slowdown=0.0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        s = timing_setting(k, n, widths, 3)
        net_ms = net(s.w, s.rc) * (1 + slowdown * (s.I > 0)) + rng.normal(0, noise)
        out.append(TimingSample(s, net_ms, crf(s.I, s.rc) + rng.normal(0, noise) if s.I else 0.0, 3))
    return out


def test_timing_models_recover_known_times_and_the_crf_is_zero_without_iterations():
    widths = [0.5, 1.0]
    net = lambda w, rc: 5 + 40 * w * rc ** 2 + 10 * rc  # noqa: E731
    crf = lambda i, rc: 20 * rc ** 2 + 30 * i * rc ** 2 + 2 * i  # noqa: E731
    samples = timing_samples(40, widths, net, crf, noise=0.3)
    model, report = fit_timing(samples, widths)
    for w, rc in ((0.5, 0.5), (1.0, 0.9), (1.0, MIN_AREA)):
        assert float(model.net_ms(w, rc)[0]) == pytest.approx(net(w, rc), abs=1.0)
    assert float(model.crf_ms(3, 0.7)[0]) == pytest.approx(crf(3, 0.7), abs=1.0)
    assert float(model.crf_ms(0, 0.7)[0]) == 0.0
    pred = model.predict([Setting(1.0, 0.9, 1.0, 2, 0), Setting(0.5, 0.8, 0.7, 1, 4)])
    assert pred[0] == pytest.approx(net(1.0, 0.9), abs=1.0)
    assert pred[1] == pytest.approx(net(0.5, 0.56) + crf(4, 0.56), abs=1.5)
    for name in ("net", "crf"):
        block = report[name]
        assert block["rmse_ms"] == pytest.approx(0.3, abs=0.25)  # the noise, measured on held-out samples
        crf_only = name == "crf"  # the CRF model is fitted and checked on the samples with I >= 1
        held = [s for k, s in enumerate(samples) if is_heldout(k, 2) and (s.setting.I > 0 or not crf_only)]
        fit = [s for k, s in enumerate(samples) if not is_heldout(k, 2) and (s.setting.I > 0 or not crf_only)]
        assert (block["samples"]["heldout"], block["samples"]["fit"]) == (len(held), len(fit))
        assert (len(held), len(fit)) == ((8, 26) if crf_only else (10, 30))
        lo, hi = block["range_ms"]
        assert lo < hi
    assert len(report["net"]["coef"]) == 6 and len(report["crf"]["coef"]) == 9
    assert report["net"]["crf_slowdown"] == pytest.approx(0.0, abs=0.02)
    # network + CRF as one prediction, checked as one on the held-out settings with a CRF: both noises together
    assert report["total"]["rmse_ms"] == pytest.approx(0.3 * math.sqrt(2), abs=0.25)
    assert report["total"]["samples"] == {"fit": 26, "heldout": 8}
    # one width: the network is a quadratic in rc alone
    one = timing_samples(20, [1.0], net, crf)
    model1, report1 = fit_timing(one, [1.0])
    assert list(report1["net"]["coef"]) == ["1", "rc", "rc^2"]
    assert float(model1.net_ms(1.0, 0.6)[0]) == pytest.approx(net(1.0, 0.6), abs=1e-6)


def test_the_crfs_slowdown_of_the_network_is_recovered_and_predicted_only_where_a_crf_runs():
    widths = [0.5, 1.0]
    net = lambda w, rc: 5 + 40 * w * rc ** 2 + 10 * rc  # noqa: E731
    crf = lambda i, rc: 20 * rc ** 2 + 30 * i * rc ** 2 + 2 * i  # noqa: E731
    samples = timing_samples(40, widths, net, crf, noise=0.1, slowdown=0.07)
    model, report = fit_timing(samples, widths)
    assert report["net"]["crf_slowdown"] == pytest.approx(0.07, abs=0.01)
    alone, with_crf = model.predict([Setting(1.0, 0.9, 1.0, 1, 0), Setting(1.0, 0.9, 1.0, 1, 3)])
    assert alone == pytest.approx(net(1.0, 0.9), abs=0.3)
    assert with_crf == pytest.approx(1.07 * net(1.0, 0.9) + crf(3, 0.9), abs=0.6)
    # the held-out error is the noise once the slowdown is modelled (a model without it would err by ~7%)
    assert report["net"]["rmse_ms"] < 0.3
    # held out: both widths, and I = 0 among the others (5 rounds of 20: five of the six I)
    held = [s.setting for k, s in enumerate(samples) if is_heldout(k, 2)]
    assert {s.w for s in held} == set(widths) and 0 in {s.I for s in held} and len({s.I for s in held}) == 5


def test_fewer_timing_samples_than_terms_are_refused():
    widths = [0.5, 1.0]
    need = min_timing_samples(widths)
    assert need - need // 4 >= len(CRF_TERMS) and need // 4 >= 1
    samples = timing_samples(need - 1, widths, lambda w, rc: w + rc, lambda i, rc: i * rc)
    with pytest.raises(FitError, match=f"fewer than the {need}"):
        fit_timing(samples, widths)
    fit_timing(timing_samples(need, widths, lambda w, rc: w + rc, lambda i, rc: i + rc ** 2 + i * rc), widths)


def brute_front(acc, dens, ok):
    out = np.zeros(len(acc), dtype=bool)
    for i in range(len(acc)):
        if not ok[i]:
            continue
        out[i] = not any(ok[j] and acc[j] >= acc[i] and dens[j] >= dens[i] and (acc[j] > acc[i] or dens[j] > dens[i])
                         for j in range(len(acc)))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_pareto_front_equals_a_brute_force_front(seed):
    rng = np.random.default_rng(seed)
    n = 300
    acc = rng.choice(np.linspace(0.4, 0.7, 12), n)          # 12 (w, I) cells, as the accuracy model gives
    dens = np.round(rng.uniform(0, 1, n), 2 if seed % 2 else 6)  # ties in density too on odd seeds
    ok = rng.uniform(size=n) < 0.7
    front = pareto_front(acc, dens, ok)
    assert (front == brute_front(acc, dens, ok)).all()
    assert front.any() and not (front & ~ok).any()


def test_pareto_front_of_edge_cases():
    assert not pareto_front([], []).any()
    assert not pareto_front([0.5, 0.6], [0.1, 0.2], [False, False]).any()
    assert pareto_front([0.5, 0.5], [0.3, 0.3]).tolist() == [True, True]  # equal points do not dominate each other
    assert pareto_front([0.5, 0.6, 0.7], [0.9, 0.5, 0.1]).tolist() == [True, True, True]
    assert pareto_front([0.5, 0.6], [0.9, 0.9]).tolist() == [False, True]


def test_the_real_time_filter_applies_the_formula_exactly():
    pred = np.array([1040.0, 1040.0001, 2080.0, 2080.1, 100.0, 5000.0])
    skip = np.array([1, 1, 2, 2, 1, 5])
    assert realtime(pred, skip, 1040).tolist() == [True, False, True, False, True, True]
    rng = np.random.default_rng(0)
    pred = rng.uniform(10, 3000, 1000)
    skip = rng.integers(1, 6, 1000)
    assert (realtime(pred, skip, 700.0) == (pred / skip <= 700.0)).all()


def test_accuracy_model_is_the_mean_and_standard_error_per_cell():
    widths = [0.5, 1.0]
    rng = np.random.default_rng(0)
    samples = []
    for k in range(48):
        s = accuracy_setting(k, widths, 0)
        samples.append(AccuracySample(k, s, 0.4 + 0.1 * s.w + 0.01 * s.I + rng.normal(0, 0.02), 0.3 + rng.normal(0, 0.02)))
    model = fit_accuracy(samples, widths)
    assert len(model.table) == 12 and all(cell["n"] == 4 for cell in model.table.values())
    mine = [x.overall_acc for x in samples if x.setting.w == 1.0 and x.setting.I == 3]
    cell = model.table[(1.0, 3)]
    assert cell["overall"] == pytest.approx(np.mean(mine))
    assert cell["overall_se"] == pytest.approx(np.std(mine, ddof=1) / 2)
    assert model.predict(Setting(1.0, 0.7, 0.9, 3, 3)) == cell["overall"]
    assert math.isnan(model.predict(Setting(0.25, 0.7, 0.9, 1, 3)))
    assert mean_se([0.5])[0] == 0.5 and math.isnan(mean_se([0.5])[1])


def test_conditional_mutual_information_sees_what_r_tells_and_what_c_does_not():
    widths = [1.0]
    samples = []
    for k in range(120):
        s = accuracy_setting(k, widths, 0)
        samples.append(AccuracySample(k, s, 0.5 + 0.3 * (s.r - 0.7) + 0.02 * s.I, 0.4))
    mi = conditional_mi(samples)
    assert mi["cells"] == 6 and mi["samples"] == 120
    assert mi["overall"]["r"] > 1.0            # accuracy is a function of r within each cell
    assert mi["overall"]["c"] < 0.3            # ... and only through r*c's correlation with c
    assert mi["per_class"]["r"] == 0.0         # a constant tells nothing


def test_density_is_r2_c2_over_s_and_its_fit_reports_the_error():
    assert float(density(0.5, 0.8, 2)) == pytest.approx(0.25 * 0.64 / 2)
    d = np.array([0.2, 0.5, 1.0])
    fit = fit_density(d, 1000 * d * np.array([1.0, 1.02, 0.99]))
    assert fit["points_per_unit"] == pytest.approx(1000, rel=0.02)
    assert fit["max_rel_error"] < 0.03


def test_sampling_space_and_shards():
    widths = [0.5, 1.0]
    assert len(cells(widths)) == 12
    for k in range(200):
        s = accuracy_setting(k, widths, 7)
        check_setting(s)
        assert (s.w, s.I) == cells(widths)[k % 12]
        t = timing_setting(k, 200, widths, 7)
        check_setting(t)
        assert t.w == widths[k % 2]
    # I in turn per width, the cycle shifted by one after each full round of 0..5
    assert [timing_setting(k, 200, widths, 7).I for k in range(24)] == \
        [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 0, 0]
    # every I (0 included: the network alone) equally often among the timing samples of each width
    for w in widths:
        its = [timing_setting(k, 240, widths, 7).I for k in range(240) if widths[k % 2] == w]
        assert [its.count(i) for i in range(6)] == [20] * 6
    assert accuracy_setting(5, widths, 7) == accuracy_setting(5, widths, 7)  # any shard draws the same setting
    # timing samples span r * c evenly for each width: one per stratum
    for w in widths:
        rcs = sorted(timing_setting(k, 40, widths, 7).rc for k in range(40) if widths[k % 2] == w)
        assert rcs[0] < 0.6 and rcs[-1] > 0.9
    cands = candidate_settings(500, widths, 4, 0)
    assert {c.s for c in cands} == {1, 2, 3, 4} and {c.I for c in cands} == set(range(6))
    assert all(c.rc >= MIN_AREA for c in cands)
    assert parse_shard("1/4") == (1, 4) and parse_shard(None) == (0, 1)
    for bad in ("4/4", "x", "1/0", "-1/2"):
        with pytest.raises(ConfigError, match="tune.shard"):
            parse_shard(bad)
    parts = [shard_indices(10, (i, 3)) for i in range(3)]
    assert sorted(sum(parts, [])) == list(range(10))
    with pytest.raises(ConfigError, match="outside the tuning space"):
        check_setting(Setting(1.0, 0.5, 0.5, 1, 0))


def test_auto_accuracy_model_adds_r_and_c_only_when_they_matter():
    from semmap.tuning.accuracy import choose_accuracy_model

    widths = [0.5, 1.0]
    rng = np.random.default_rng(3)

    def samples(slope):
        out = []
        for k in range(96):
            s = accuracy_setting(k, widths, 1)
            acc = 0.5 + 0.1 * s.w + 0.01 * s.I + slope * (s.c - 0.75) + rng.normal(0, 0.03)
            out.append(AccuracySample(k, s, acc, acc - 0.2))
        return out

    model, info = choose_accuracy_model(samples(0.4), widths, "auto", "overall")
    assert info["kind"] == "additive" and info["f_test"]["overall"]["p"] < 1e-6
    assert info["slopes"]["overall"]["c"] == pytest.approx(0.4, abs=0.05)
    assert model.predict(Setting(1.0, 0.75, 1.0, 1, 2)) - model.predict(Setting(1.0, 0.75, 0.5, 1, 2)) == \
        pytest.approx(0.2, abs=0.03)
    assert info["loo_rmse"]["additive"]["overall"] < info["loo_rmse"]["mean"]["overall"]
    model, info = choose_accuracy_model(samples(0.0), widths, "auto", "overall")
    assert info["kind"] == "mean" and info["f_test"]["overall"]["p"] > 0.05
    assert model.predict(Setting(1.0, 0.75, 1.0, 1, 2)) == model.predict(Setting(1.0, 0.75, 0.5, 1, 2))
    with pytest.raises(ValueError, match="additive accuracy model needs more samples"):
        choose_accuracy_model(samples(0.0)[:13], widths, "additive", "overall")


def test_the_chosen_setting_follows_the_one_standard_error_rule():
    from semmap.tasks.tune import choose

    def row(acc, dens, se=0.02, front=True):
        return {"pred_overall_acc": acc, "pred_overall_se": se, "pred_class_acc": acc, "pred_class_se": se,
                "density": dens, "on_front": front}

    rows = [row(0.80, 0.1), row(0.79, 0.4), row(0.785, 0.6), row(0.70, 0.9), row(0.95, 1.0, front=False)]
    assert choose(rows, "overall", "accuracy", 0.0) is rows[0]
    assert choose(rows, "overall", "accuracy_se", 0.0) is rows[2]  # within 0.02 of 0.80, densest
    assert choose(rows, "overall", "density", 0.0) is rows[3]
    assert choose(rows, "overall", "accuracy", 0.5) is rows[2]
    assert choose(rows, "overall", "accuracy_se", 0.95) is None


def test_jackknife_over_views_whose_confusions_grew_to_different_sizes():
    """nyu40 views: one holds ids up to 40 (a 41x41 confusion), another only ScanNet-range ids (21x21)."""
    import torch

    from semmap.evaluation.maps import Score2D
    from semmap.tuning.measure import jackknife_se, pooled

    views = []
    for top, seed in ((40, 0), (20, 1), (35, 2)):
        gen = torch.Generator().manual_seed(seed)
        truth = torch.randint(1, top + 1, (30, 30), generator=gen)
        predicted = torch.where(torch.rand(30, 30, generator=gen) < 0.7, truth,
                                torch.randint(1, top + 1, (30, 30), generator=gen))
        score = Score2D()
        score.add(predicted, truth)
        views.append(score)
    assert [v.confusion.shape[0] for v in views] == [41, 21, 36]
    total = pooled(views)
    rest = [total.minus(v) for v in views]
    assert all(r.confusion.shape == (41, 41) and int(r.confusion.sum()) == 1800 for r in rest)
    values = torch.tensor([r.metrics()["overall_acc"] for r in rest], dtype=torch.float64)
    expected = math.sqrt(2 / 3 * float(((values - values.mean()) ** 2).sum()))
    assert jackknife_se(views, "overall_acc") == pytest.approx(expected) and expected > 0
