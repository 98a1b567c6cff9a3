//! Means and 95 % confidence intervals (Student t) of the benchmark's metrics.

/// Two-sided 95 % quantiles t_{0.975, df} of Student's t distribution for df = 1 to 30.
const T_975: [f64; 30] = [
    12.706_204_736,
    4.302_652_730,
    3.182_446_305,
    2.776_445_105,
    2.570_581_836,
    2.446_911_851,
    2.364_624_252,
    2.306_004_135,
    2.262_157_163,
    2.228_138_852,
    2.200_985_160,
    2.178_812_830,
    2.160_368_656,
    2.144_786_688,
    2.131_449_546,
    2.119_905_299,
    2.109_815_578,
    2.100_922_040,
    2.093_024_054,
    2.085_963_447,
    2.079_613_845,
    2.073_873_068,
    2.068_657_610,
    2.063_898_562,
    2.059_538_553,
    2.055_529_439,
    2.051_830_516,
    2.048_407_142,
    2.045_229_642,
    2.042_272_456,
];

/// The 0.975 quantile of the standard normal distribution.
const Z_975: f64 = 1.959_963_984_540_054;

/// The 0.975 quantile t_{0.975, df} of Student's t distribution with `df` degrees of
/// freedom: exact (to 1e-9) for df ≤ 30 from a table, above that the Cornish-Fisher
/// expansion in 1/df (error below 1e-6 there). `df = 0` has none (`NaN`).
///
/// ```
/// use adaptigrip_sim::stats::t_975;
/// assert!((t_975(2) - 4.302_652_73).abs() < 1e-8);
/// assert!((t_975(1000) - 1.962_339).abs() < 1e-5);
/// assert!(t_975(0).is_nan());
/// ```
pub fn t_975(df: u64) -> f64 {
    match df {
        0 => f64::NAN,
        1..=30 => T_975[df as usize - 1],
        _ => {
            let z = Z_975;
            let n = df as f64;
            let (z3, z5, z7, z9) = (z.powi(3), z.powi(5), z.powi(7), z.powi(9));
            z + (z3 + z) / (4.0 * n)
                + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * n * n)
                + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * n.powi(3))
                + (79.0 * z9 + 776.0 * z7 + 1482.0 * z5 - 1920.0 * z3 - 945.0 * z)
                    / (92_160.0 * n.powi(4))
        }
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
    fn the_expansion_joins_the_table() {
        // t_{0.975,31} = 2.039513, t_{0.975,60} = 2.000298, t_{0.975,120} = 1.979930
        assert!((t_975(31) - 2.039_513_4).abs() < 1e-6, "{}", t_975(31));
        assert!((t_975(60) - 2.000_297_8).abs() < 1e-6, "{}", t_975(60));
        assert!((t_975(120) - 1.979_930_4).abs() < 1e-6, "{}", t_975(120));
        for df in 30..200 {
            assert!(t_975(df + 1) < t_975(df), "decreasing at {df}");
        }
    }
}
