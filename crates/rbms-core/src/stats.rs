//! Small statistics helpers shared by evaluation, MFMC and the experiments.

/// Sample mean and standard error of the mean (`s / sqrt(n)`, with the
/// `n - 1` sample standard deviation; 0 for fewer than two values).
pub fn mean_and_standard_error(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

/// A confidence interval `[lo, hi]` at level `confidence`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
    /// Nominal coverage, in (0, 1).
    pub confidence: f64,
}

/// The `q`-quantile of `xs` (linear between order statistics; NaN if
/// empty).
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let at = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, f) = (at.floor() as usize, at.fract());
    if i + 1 < v.len() {
        v[i] + f * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

/// The two-sided percentile interval of bootstrap replicates `xs`.
pub fn percentile_interval(xs: &[f64], confidence: f64) -> Interval {
    let tail = (1.0 - confidence) / 2.0;
    Interval {
        lo: quantile(xs, tail),
        hi: quantile(xs, 1.0 - tail),
        confidence,
    }
}

/// The percentile interval of `replicates`, shifted so that it is centred
/// on `estimate` as the replicates are on their mean. MFMC replicates that
/// redraw the start states are centred on the estimator's mean given the
/// data (smoother than one estimate), while their spread is one estimate's
/// (data and start states): the plain percentile interval then covers far
/// more often than nominal; re-centred, it covers at about the nominal
/// rate (`tests/bootstrap.rs`).
pub fn recentred_interval(estimate: f64, replicates: &[f64], confidence: f64) -> Interval {
    let i = percentile_interval(replicates, confidence);
    let shift = estimate - replicates.iter().sum::<f64>() / replicates.len() as f64;
    Interval {
        lo: i.lo + shift,
        hi: i.hi + shift,
        confidence,
    }
}

/// The binomial law's tails: `(P(X <= k), P(X >= k))` for `X ~
/// Binomial(n, p)`, each summed over its own terms (no `1 - x`, which
/// would lose a small tail), in logs so that `(1 - p)^n` does not
/// underflow for large `n`.
pub fn binomial_tails(k: usize, n: usize, p: f64) -> (f64, f64) {
    if p <= 0.0 {
        return (1.0, if k == 0 { 1.0 } else { 0.0 });
    }
    if p >= 1.0 {
        return (
            if k >= n { 1.0 } else { 0.0 },
            if k <= n { 1.0 } else { 0.0 },
        );
    }
    let (ln_p, ln_q) = (p.ln(), (-p).ln_1p());
    let mut ln_term = n as f64 * ln_q;
    let (mut at_most, mut at_least) = (0.0, 0.0);
    for i in 0..=n {
        let term = ln_term.exp();
        if i <= k {
            at_most += term;
        }
        if i >= k {
            at_least += term;
        }
        ln_term += ((n - i) as f64).ln() - ((i + 1) as f64).ln() + ln_p - ln_q;
    }
    (at_most.min(1.0), at_least.min(1.0))
}

#[cfg(test)]
mod tests {
    /// The tails against values computed independently (exact sums of
    /// the binomial terms): a bootstrap test's early stop rests on them.
    #[test]
    fn binomial_tails_are_the_binomial_law() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.max(1e-300) + 1e-15;
        // P(X = 0) for n = 100, p = 0.05 is 0.95^100.
        let (at_most, at_least) = super::binomial_tails(0, 100, 0.05);
        assert!(close(at_most, 0.95f64.powi(100)), "{at_most}");
        assert!(close(at_least, 1.0), "{at_least}");
        // n = 10, p = 0.3: P(X <= 2) and P(X >= 2) by direct sums.
        let choose = |n: u64, k: u64| (1..=k).fold(1u64, |c, i| c * (n + 1 - i) / i) as f64;
        let pmf = |i: u64| choose(10, i) * 0.3f64.powi(i as i32) * 0.7f64.powi(10 - i as i32);
        let (at_most, at_least) = super::binomial_tails(2, 10, 0.3);
        assert!(close(at_most, (0..=2).map(pmf).sum()), "{at_most}");
        assert!(close(at_least, (2..=10).map(pmf).sum()), "{at_least}");
        // A tail far below 1 keeps its digits, and a large n does not underflow.
        let (_, tiny) = super::binomial_tails(40, 50, 0.05);
        assert!(tiny > 0.0 && tiny < 1e-30, "{tiny}");
        let (half, _) = super::binomial_tails(500, 1000, 0.5);
        assert!((half - 0.5).abs() < 0.02, "{half}");
        assert_eq!(super::binomial_tails(3, 5, 0.0), (1.0, 0.0));
        assert_eq!(super::binomial_tails(5, 5, 1.0), (1.0, 1.0));
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let xs = [3.0, 1.0, 2.0, 4.0, 5.0];
        assert_eq!(super::quantile(&xs, 0.0), 1.0);
        assert_eq!(super::quantile(&xs, 0.5), 3.0);
        assert_eq!(super::quantile(&xs, 0.125), 1.5);
        assert_eq!(super::quantile(&xs, 1.0), 5.0);
        let i = super::percentile_interval(&xs, 0.5);
        assert_eq!((i.lo, i.hi), (2.0, 4.0));
    }

    #[test]
    fn known_values() {
        let (m, se) = super::mean_and_standard_error(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((se - (1.666_666_666_666_666_7f64 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(super::mean_and_standard_error(&[5.0]), (5.0, 0.0));
    }
}
