//! Interval estimates for success rates: Wilson score intervals for one rate and Newcombe's
//! hybrid score interval for the difference of two, so that every table says how far its
//! rates can be trusted at 10 (C2C), 50 (per reveal threshold) or 300 (BARN) episodes.
//!
//! Written out here because they are a few lines of closed-form arithmetic; a statistics crate
//! would add a dependency for two formulas.

/// The two-sided 95 % normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval `(low, high)` of a success rate with `ok` successes in `n` trials at
/// normal quantile `z`; `(0, 1)` when `n == 0`.
pub fn wilson(ok: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let n = n as f64;
    let p = ok as f64 / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 or n successes the bound is exactly 0 or 1 (the formula leaves 1e-16 of rounding).
    let low = if ok == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let high = if ok as f64 == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (low, high)
}

/// Newcombe's hybrid score interval (his method 10) for the difference `p1 - p2` of two
/// independent success rates, from their Wilson intervals.
pub fn newcombe_difference(ok1: usize, n1: usize, ok2: usize, n2: usize, z: f64) -> (f64, f64) {
    let p1 = ok1 as f64 / n1.max(1) as f64;
    let p2 = ok2 as f64 / n2.max(1) as f64;
    let (l1, u1) = wilson(ok1, n1, z);
    let (l2, u2) = wilson(ok2, n2, z);
    let d = p1 - p2;
    let low = d - ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt();
    let high = d + ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt();
    (low, high)
}

/// Whether two success rates differ at the 95 % level (Newcombe's interval excludes 0).
pub fn differ(ok1: usize, n1: usize, ok2: usize, n2: usize) -> bool {
    let (lo, hi) = newcombe_difference(ok1, n1, ok2, n2, Z95);
    lo > 0.0 || hi < 0.0
}

/// Two-sided exact McNemar p-value for paired outcomes: `b` pairs where only the first
/// method succeeded, `c` where only the second did (pairs where both or neither succeeded
/// carry no information). Under equal rates the discordant pairs split as Binomial(b + c,
/// 1/2); the p-value is twice the smaller tail, at most 1. Summed in log space so thousands of
/// pairs neither underflow nor overflow.
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    let k = b.min(c);
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    let mut ln_choose = 0.0f64; // ln C(n, i)
    let mut tail = 0.0f64;
    for i in 0..=k {
        tail += (ln_choose + ln_half_n).exp();
        ln_choose += ((n - i) as f64).ln() - ((i + 1) as f64).ln();
    }
    (2.0 * tail).min(1.0)
}

/// `0.92 [0.89, 0.95]`: a rate with its 95 % Wilson interval; `-` without trials.
pub fn rate_with_interval(ok: usize, n: usize) -> String {
    if n == 0 {
        return "-".into();
    }
    let (lo, hi) = wilson(ok, n, Z95);
    format!("{:.2} [{lo:.2}, {hi:.2}]", ok as f64 / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: (f64, f64), b: (f64, f64)) {
        assert!(
            (a.0 - b.0).abs() < 5e-5 && (a.1 - b.1).abs() < 5e-5,
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn mcnemar_matches_exact_binomial_tails() {
        // 2 * sum_{i <= 21} C(65, i) / 2^65 = 0.0059184 (exact rational arithmetic).
        assert!(
            (mcnemar_exact(44, 21) - 0.005_918_4).abs() < 1e-7,
            "{}",
            mcnemar_exact(44, 21)
        );
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert!((mcnemar_exact(5, 0) - 0.0625).abs() < 1e-15);
        assert!((mcnemar_exact(0, 5) - 0.0625).abs() < 1e-15);
        assert_eq!(mcnemar_exact(3, 3), 1.0);
        // Thousands of pairs: no underflow to 0 or NaN.
        let p = mcnemar_exact(1050, 950);
        assert!((p - 0.026_824_1).abs() < 1e-6, "{p}");
        let p = mcnemar_exact(3000, 0);
        assert!(p.is_finite() && p < 1e-300, "{p}");
    }

    #[test]
    fn wilson_matches_published_values() {
        // Newcombe (1998), Table I: 81/263 -> 0.2553-0.3662, 15/148 -> 0.0624-0.1605,
        // 0/20 -> 0-0.1611, 1/29 -> 0.0061-0.1718.
        close(wilson(81, 263, Z95), (0.2553, 0.3662));
        close(wilson(15, 148, Z95), (0.0624, 0.1605));
        close(wilson(0, 20, Z95), (0.0, 0.1611));
        close(wilson(1, 29, Z95), (0.0061, 0.1718));
        // Symmetry and the edges.
        let (lo, hi) = wilson(3, 10, Z95);
        let (lo2, hi2) = wilson(7, 10, Z95);
        assert!((lo - (1.0 - hi2)).abs() < 1e-12 && (hi - (1.0 - lo2)).abs() < 1e-12);
        assert_eq!(wilson(10, 10, Z95).1, 1.0);
        assert_eq!(wilson(0, 0, Z95), (0.0, 1.0));
    }

    #[test]
    fn newcombe_matches_published_values() {
        // Newcombe (1998b), Table II, method 10: 56/70 - 48/80 -> 0.0524 to 0.3339;
        // 9/10 - 3/10 -> 0.1705 to 0.8090.
        close(newcombe_difference(56, 70, 48, 80, Z95), (0.0524, 0.3339));
        close(newcombe_difference(9, 10, 3, 10, Z95), (0.1705, 0.8090));
        assert!(differ(9, 10, 3, 10));
        assert!(
            !differ(10, 10, 8, 10),
            "two failures in ten is not significant"
        );
        assert!(differ(295, 300, 276, 300));
    }

    #[test]
    fn formatted_rate_carries_its_interval() {
        assert_eq!(rate_with_interval(5, 10), "0.50 [0.24, 0.76]");
        assert_eq!(rate_with_interval(0, 0), "-");
    }
}
