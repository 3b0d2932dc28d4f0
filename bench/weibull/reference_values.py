"""Independent reference values for the grainbreak-stats tests (scipy/numpy).

Run: bench/.venv/bin/python bench/weibull/reference_values.py
Prints the numbers hard-coded in crates/stats/tests/*.rs, computed here without any
grainbreak code: scipy.stats.weibull_min.fit(floc=0) for the MLE, numpy.polyfit on the
Weibull plot for least squares, a profile likelihood maximised numerically by
scipy.optimize for the likelihood-ratio intervals, scipy.optimize.curve_fit for regressions.
"""
import numpy as np
from scipy import stats, optimize

SMALL = np.array([12.3, 15.1, 17.8, 9.4, 21.0, 14.2, 18.9, 11.7, 16.5, 13.3, 19.6, 10.8])


def lsq(x, ps):
    k = (ps > 0) & (ps < 1)
    b, a = np.polyfit(np.log(x[k]), np.log(-np.log(ps[k])), 1)
    return b, np.exp(-a / b)


def plotting(x):
    x = np.sort(x)
    n = len(x)
    i = np.arange(1, n + 1)
    return x, {
        "paper": np.array([(x >= v).sum() / n for v in x]),
        "paper-rank": (n - i + 1) / n,
        "mean-rank": 1 - i / (n + 1),
        "hazen": 1 - (i - 0.5) / n,
        "bernard": 1 - (i - 0.3) / (n + 0.4),
    }


def ll(x, m, s):
    return stats.weibull_min.logpdf(x, m, scale=s).sum()


def lr_ci(x, level=0.95):
    m, _, s = stats.weibull_min.fit(x, floc=0)
    lmax = ll(x, m, s)
    q = stats.chi2.ppf(level, 1)
    prof_m = lambda mm: -optimize.minimize_scalar(lambda ls: -ll(x, mm, np.exp(ls)),
                                                  bounds=(np.log(s) - 3, np.log(s) + 3),
                                                  method="bounded",
                                                  options={"xatol": 1e-12}).fun
    prof_s = lambda ss: -optimize.minimize_scalar(lambda lm: -ll(x, np.exp(lm), ss),
                                                  bounds=(np.log(m) - 4, np.log(m) + 4),
                                                  method="bounded",
                                                  options={"xatol": 1e-12}).fun
    fm = lambda mm: 2 * (lmax - prof_m(mm)) - q
    fs = lambda ss: 2 * (lmax - prof_s(ss)) - q
    return (m, s,
            [optimize.brentq(fm, m / 5, m, xtol=1e-12), optimize.brentq(fm, m, m * 5, xtol=1e-12)],
            [optimize.brentq(fs, s / 3, s, xtol=1e-12), optimize.brentq(fs, s, s * 3, xtol=1e-12)])


def exact_mle(x):
    """Root of the MLE profile equation in 40-digit arithmetic (mpmath): scipy's
    weibull_min.fit stops its optimiser at ~1e-7 relative, so it is not exact."""
    from mpmath import mp, mpf, log, findroot
    mp.dps = 40
    v = [mpf(repr(float(a))) for a in x]
    mean_ln = sum(log(a) for a in v) / len(v)
    g = lambda m: sum(a ** m * log(a) for a in v) / sum(a ** m for a in v) - 1 / m - mean_ln
    m = findroot(g, stats.weibull_min.fit(x, floc=0)[0])
    s = (sum(a ** m for a in v) / len(v)) ** (1 / m)
    return float(m), float(s)


def weibull_refs(name, x):
    m, s, mci, sci = lr_ci(x)
    print(f"{name}: n={len(x)} MLE (scipy) m={m!r} sigma0={s!r}")
    print(f"  MLE exact (mpmath) m, sigma0 = {exact_mle(x)!r}")
    print(f"  LR 95% m_ci={mci!r} sigma0_ci={sci!r}")
    xs, pss = plotting(x)
    for k, ps in pss.items():
        mm, ss = lsq(xs, ps)
        print(f"  LSQ {k}: m={mm!r} sigma0={ss!r}")


weibull_refs("small", SMALL)
try:
    glass = np.loadtxt("/work/shared/data/glass-fibre-strength/smith_naylor_1987_glass_fibre_strength.csv", skiprows=1)
    weibull_refs("glass", glass)
except OSError:
    print("glass-fibre data not found; skipped")

# Regression data set: F_D-like x, y with noise, fixed numbers.
X = np.array([1.20, 1.28, 1.35, 1.41, 1.50, 1.57, 1.63, 1.72, 1.80, 1.88, 1.95, 2.00])
Y = np.array([2.31, 2.40, 2.43, 2.55, 2.61, 2.74, 2.80, 2.95, 3.11, 3.20, 3.41, 3.46])


def report(name, f, p, x=X, y=Y):
    r = y - f(x, *p)
    sse = (r ** 2).sum()
    r2 = 1 - sse / ((y - y.mean()) ** 2).sum()
    print(f"{name}: params={list(map(float, p))!r} r2={r2!r} mse={sse / len(y)!r}")
    if name != "exp-loglin":
        # Standard errors as curve_fit reports them (pcov, absolute_sigma=False), started at
        # the solution so that pcov is evaluated there.
        _, pcov = optimize.curve_fit(f, x, y, p0=p, xtol=1e-15, ftol=1e-15, gtol=1e-15, maxfev=100000)
        print(f"  se={list(map(float, np.sqrt(np.diag(pcov))))!r}")


lin = np.polyfit(X, Y, 1)
report("linear", lambda x, a, b: a + b * x, [lin[1], lin[0]])
ll_b, ll_a = np.polyfit(X, np.log(Y), 1)
report("exp-loglin", lambda x, a, b: a * np.exp(b * x), [np.exp(ll_a), ll_b])
_, cov = np.polyfit(X, np.log(Y), 1, cov=True)  # cov scaled by SS_res / (n - 2)
print(f"  se (ln-space, delta method for a)={[float(np.exp(ll_a) * np.sqrt(cov[1, 1])), float(np.sqrt(cov[0, 0]))]!r}")
fexp = lambda x, a, b: a * np.exp(b * x)
p, _ = optimize.curve_fit(fexp, X, Y, p0=[np.exp(ll_a), ll_b], xtol=1e-14, ftol=1e-14, gtol=1e-14, maxfev=100000)
report("exp", fexp, p)
foff = lambda x, a, b, c: a * np.exp(b * x) + c
p, _ = optimize.curve_fit(foff, X, Y, p0=[0.1, 1.5, 2.0], xtol=1e-15, ftol=1e-15, gtol=1e-15, maxfev=100000)
report("exp-offset", foff, p)
fpow = lambda x, a, b: a * x ** b
pb, pa = np.polyfit(np.log(X), np.log(Y), 1)
p, _ = optimize.curve_fit(fpow, X, Y, p0=[np.exp(pa), pb], xtol=1e-14, ftol=1e-14, gtol=1e-14, maxfev=100000)
report("power", fpow, p)

# Two groups (before / after breakage style) for Chow's F test.
X2 = np.array([0.9, 1.0, 1.1, 1.25, 1.3, 1.45, 1.5, 1.6, 1.7, 1.8])
Y2 = np.array([2.62, 2.60, 2.71, 2.69, 2.80, 2.78, 2.90, 2.86, 2.99, 3.01])


def chow(f, p0, k):
    def fitsse(x, y):
        p, _ = optimize.curve_fit(f, x, y, p0=p0, xtol=1e-15, ftol=1e-15, gtol=1e-15, maxfev=100000)
        return ((y - f(x, *p)) ** 2).sum()
    s1, s2 = fitsse(X, Y), fitsse(X2, Y2)
    sp = fitsse(np.concatenate([X, X2]), np.concatenate([Y, Y2]))
    dfd = len(X) + len(X2) - 2 * k
    F = ((sp - s1 - s2) / k) / ((s1 + s2) / dfd)
    return F, stats.f.sf(F, k, dfd), dfd


print("chow linear (F, p, df_den) =", chow(lambda x, a, b: a + b * x, [0, 1], 2))
print("chow exp (F, p, df_den) =", chow(lambda x, a, b: a * np.exp(b * x), [1.2, 0.5], 2))
# A second group close to the first group's line: a moderate p-value.
X3 = np.array([1.22, 1.33, 1.47, 1.60, 1.75, 1.90])
Y3 = 0.45 + 1.49 * X3 + np.array([0.03, -0.04, 0.05, -0.02, 0.06, -0.03])
X2, Y2 = X3, Y3
print("Y3 =", list(map(float, Y3)))
print("chow linear, close groups (F, p, df_den) =", chow(lambda x, a, b: a + b * x, [0, 1], 2))

# Monte Carlo unbiasing factor of the MLE modulus, 1 / E[m_hat / m] (m_hat / m is pivotal,
# so Weibull(1, 1) samples suffice), against Ross (1996): (n - 2) / (n - 0.68).
from scipy.optimize import brentq  # noqa: E402


def mle_m(x):
    u = np.log(x) - np.log(x).mean()
    g = lambda m: (np.exp(m * (u - u.max())) * u).sum() / np.exp(m * (u - u.max())).sum() - 1 / m
    return brentq(g, 1e-3, 1e4)


rng = np.random.default_rng(3)
for n in [5, 10, 20, 30, 60]:
    ms = [mle_m(rng.weibull(1.0, n)) for _ in range(20000)]
    print(f"unbiasing n={n}: Monte Carlo {1 / np.mean(ms):.4f}, Ross {(n - 2) / (n - 0.68):.4f}")

# Size effect: log-log least squares of strength on size, against -3/m of the pooled MLE.
D = np.array([1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 1.25, 1.55, 1.85])
slope, icpt = np.polyfit(np.log(D), np.log(SMALL), 1)
print(f"size effect: exponent={slope!r} prefactor={np.exp(icpt)!r} predicted={-3 / exact_mle(SMALL)[0]!r}")
