//! Statistics for evaluation reports: Wilson score intervals, AUROC, summaries.

use serde::{Deserialize, Serialize};

/// Wilson score interval for `successes` out of `n` at 95 % (z = 1.959964). For n = 0 the
/// interval is the whole [0, 1].
pub fn wilson95(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, successes as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * ((p * (1.0 - p) / n) + z * z / (4.0 * n * n)).sqrt() / denom;
    // At 0 % and 100 % the bound is exactly the rate; rounding must not move it inside.
    let lo = if successes == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if successes as f64 == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    [lo, hi]
}

/// Area under the ROC curve of `scores` as a detector of `positives` vs `negatives`
/// (higher score = more likely positive): the Mann–Whitney U statistic, ties counted half.
/// `None` when either class is empty or a score is NaN.
pub fn auroc(positives: &[f64], negatives: &[f64]) -> Option<f64> {
    if positives.is_empty() || negatives.is_empty() {
        return None;
    }
    if positives.iter().chain(negatives).any(|v| v.is_nan()) {
        return None;
    }
    let mut all: Vec<(f64, bool)> = positives
        .iter()
        .map(|&v| (v, true))
        .chain(negatives.iter().map(|&v| (v, false)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Average ranks over ties.
    let mut rank_sum_pos = 0.0;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let avg_rank = (i + j) as f64 / 2.0 + 1.0;
        rank_sum_pos += avg_rank * all[i..=j].iter().filter(|x| x.1).count() as f64;
        i = j + 1;
    }
    let (np, nn) = (positives.len() as f64, negatives.len() as f64);
    Some((rank_sum_pos - np * (np + 1.0) / 2.0) / (np * nn))
}

/// Mean, median and 95th percentile (nearest-rank) of finite values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Arithmetic mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
}

/// Summary of the finite values of `xs`; `None` if there are none.
pub fn summarize(xs: &[f64]) -> Option<Summary> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    let median = if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        (v[v.len() / 2 - 1] + v[v.len() / 2]) / 2.0
    };
    Some(Summary {
        mean: v.iter().sum::<f64>() / v.len() as f64,
        median,
        p95: q(0.95),
    })
}

/// Spread of a set of goals from stochastic passes: the population standard deviation
/// over the passes of each joint channel (0–5; the gripper is ignored), averaged over the
/// six channels. Radians. NaN for an empty set or non-finite goals.
pub fn goal_spread(passes: &[[f32; 7]]) -> f64 {
    if passes.is_empty() {
        return f64::NAN;
    }
    let k = passes.len() as f64;
    let mut total = 0.0;
    for j in 0..6 {
        let mean = passes.iter().map(|g| g[j] as f64).sum::<f64>() / k;
        let var = passes
            .iter()
            .map(|g| (g[j] as f64 - mean).powi(2))
            .sum::<f64>()
            / k;
        total += var.sqrt();
    }
    total / 6.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // 81 of 263: Wilson 95 % interval (0.2553, 0.3662) (Newcombe 1998, example).
        let [lo, hi] = wilson95(81, 263);
        assert!(
            (lo - 0.2553).abs() < 5e-4 && (hi - 0.3662).abs() < 5e-4,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(500, 500);
        assert!(hi == 1.0 && (lo - 0.99238).abs() < 1e-4, "{lo}");
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
        assert_eq!(wilson95(10, 10)[1], 1.0);
        assert_eq!(wilson95(0, 3)[0], 0.0);
    }

    #[test]
    fn auroc_of_separable_random_and_tied_scores() {
        assert_eq!(auroc(&[2.0, 3.0], &[0.0, 1.0]), Some(1.0));
        assert_eq!(auroc(&[0.0, 1.0], &[2.0, 3.0]), Some(0.0));
        assert_eq!(auroc(&[1.0, 1.0], &[1.0]), Some(0.5));
        // 3 of 4 positive/negative pairs ordered correctly.
        assert_eq!(auroc(&[1.0, 3.0], &[0.0, 2.0]), Some(0.75));
        assert_eq!(auroc(&[], &[1.0]), None);
    }

    #[test]
    fn summary_of_small_sets() {
        let s = summarize(&[1.0, 2.0, 3.0, 4.0, f64::NAN]).unwrap();
        assert_eq!((s.mean, s.median, s.p95), (2.5, 2.5, 4.0));
        assert!(summarize(&[f64::NAN]).is_none());
    }
}
