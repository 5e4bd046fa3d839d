//! Order statistics shared by the stages.

/// The median of `values` (sorted in place); the mean of the two middle ones for an even count.
/// NaN for none.
pub fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// The `q` quantile of ascending `sorted` values by the nearest rank (q in [0, 1]); NaN for none.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// One step of a first-order Gauss–Markov process of stationary σ and correlation time `tau`
/// over `dt` (same unit), driven by the standard normal draw `w`.
pub fn gauss_markov(x: f64, sigma: f64, tau: f64, dt: f64, w: f64) -> f64 {
    let phi = (-dt / tau).exp();
    phi * x + sigma * (1.0 - phi * phi).sqrt() * w
}

#[cfg(test)]
mod tests {
    #[test]
    fn medians_and_quantiles_by_hand() {
        assert_eq!(super::median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(super::median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(super::median(&mut []).is_nan());
        let sorted = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0];
        assert_eq!(
            (
                super::quantile(&sorted, 0.5),
                super::quantile(&sorted, 0.9),
                super::quantile(&sorted, 1.0)
            ),
            (5.0, 9.0, 10.0)
        );
    }
}
