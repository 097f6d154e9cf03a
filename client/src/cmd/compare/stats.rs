//! The statistics of Malis Sec. 5: median, average (absolute) deviation and maximum of an
//! error over the samples.

/// Summary of one error (degrees) over the samples that produced an estimate.
#[derive(Debug, Clone, Copy, Default)]
pub struct Summary {
    pub median: f64,
    /// Mean absolute deviation about the mean, (1/n) sum |e_i - mean|.
    pub mean_abs_dev: f64,
    pub max: f64,
    pub count: usize,
}

/// Summary of `values` (NaN entries are ignored: an undefined error, e.g. the translation
/// direction of a pure rotation). All NaN or empty: every field NaN, count 0.
pub fn summarize(values: &[f64]) -> Summary {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return Summary {
            median: f64::NAN,
            mean_abs_dev: f64::NAN,
            max: f64::NAN,
            count: 0,
        };
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    let mean = v.iter().sum::<f64>() / n as f64;
    let mean_abs_dev = v.iter().map(|x| (x - mean).abs()).sum::<f64>() / n as f64;
    Summary {
        median,
        mean_abs_dev,
        max: v[n - 1],
        count: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        let s = summarize(&[3.0, 1.0, 2.0, f64::NAN, 10.0]);
        assert_eq!(s.count, 4);
        assert_eq!(s.median, 2.5);
        assert_eq!(s.max, 10.0);
        // mean 4: deviations 1, 3, 2, 6 -> 3.
        assert_eq!(s.mean_abs_dev, 3.0);
        assert!(summarize(&[f64::NAN]).median.is_nan());
    }
}
