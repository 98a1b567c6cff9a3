//! Means and 95 % confidence intervals (Student t) of the benchmark's metrics.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// The 0.975 quantile t_{0.975, df} of Student's t distribution with `df` degrees of
/// freedom (statrs' inverse CDF). `df = 0` has none (`NaN`).
///
/// ```
/// use adaptigrip_sim::stats::t_975;
/// assert!((t_975(2) - 4.302_652_73).abs() < 1e-8);
/// assert!((t_975(1000) - 1.962_339).abs() < 1e-5);
/// assert!(t_975(0).is_nan());
/// ```
pub fn t_975(df: u64) -> f64 {
    match StudentsT::new(0.0, 1.0, df as f64) {
        Ok(t) if df > 0 => t.inverse_cdf(0.975),
        _ => f64::NAN,
    }
}

/// The mean of `values` and the half-width of its two-sided 95 % confidence interval,
/// t_{0.975, n-1} · s / √n with s the sample standard deviation (n − 1 in the
/// denominator). The half-width is `None` for fewer than two values; the mean of no values
/// is `NaN`.
///
/// ```
/// use adaptigrip_sim::stats::mean_ci95;
/// // s = 1, n = 3: 4.302653 / sqrt(3) = 2.484138
/// let (mean, half) = mean_ci95(&[1.0, 2.0, 3.0]);
/// assert_eq!(mean, 2.0);
/// assert!((half.unwrap() - 2.484_138).abs() < 1e-6);
/// assert_eq!(mean_ci95(&[5.0]), (5.0, None));
/// ```
pub fn mean_ci95(values: &[f64]) -> (f64, Option<f64>) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, None);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, None);
    }
    let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let half = t_975(n as u64 - 1) * (variance / n as f64).sqrt();
    (mean, Some(half))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_sample_against_the_hand_computed_interval() {
        // 0.040, 0.050, 0.048, 0.046: mean 0.046, deviations -0.006, 0.004, 0.002, 0;
        // s^2 = (36 + 16 + 4 + 0) e-6 / 3 = 18.667e-6, s = 4.3205e-3, s/sqrt(4) = 2.1602e-3;
        // t_{0.975,3} = 3.182446, half-width = 6.8748e-3.
        let (mean, half) = mean_ci95(&[0.040, 0.050, 0.048, 0.046]);
        assert!((mean - 0.046).abs() < 1e-15);
        let expected = 3.182_446_305 * (56e-6_f64 / 3.0).sqrt() / 2.0;
        assert!((half.unwrap() - expected).abs() < 1e-12);
        assert!((half.unwrap() - 6.8748e-3).abs() < 1e-7);
    }

    #[test]
    fn identical_values_have_a_zero_interval() {
        assert_eq!(mean_ci95(&[0.3; 5]), (0.3, Some(0.0)));
        assert_eq!(mean_ci95(&[]).1, None);
    }

    #[test]
    fn quantiles_match_published_tables() {
        // Published t_{0.975, df}: 12.706205 (1), 3.182446 (3), 2.228139 (10), 2.042272 (30).
        for (df, published) in [
            (1, 12.706_204_7),
            (3, 3.182_446_3),
            (10, 2.228_138_9),
            (30, 2.042_272_5),
        ] {
            assert!(
                (t_975(df) - published).abs() < 1e-6,
                "df {df}: {}",
                t_975(df)
            );
        }
        // t_{0.975,31} = 2.039513, t_{0.975,60} = 2.000298, t_{0.975,120} = 1.979930
        assert!((t_975(31) - 2.039_513_4).abs() < 1e-6, "{}", t_975(31));
        assert!((t_975(60) - 2.000_297_8).abs() < 1e-6, "{}", t_975(60));
        assert!((t_975(120) - 1.979_930_4).abs() < 1e-6, "{}", t_975(120));
        for df in 1..200 {
            assert!(t_975(df + 1) < t_975(df), "decreasing at {df}");
        }
    }
}
