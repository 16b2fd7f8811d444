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

#[cfg(test)]
mod tests {
    #[test]
    fn known_values() {
        let (m, se) = super::mean_and_standard_error(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((se - (1.666_666_666_666_666_7f64 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(super::mean_and_standard_error(&[5.0]), (5.0, 0.0));
    }
}
