//! Angle wrap-around (SPEC §2): every compared angle lives in (−π, π].

use std::f64::consts::PI;

/// Wrap an angle to (−π, π]. NaN stays NaN.
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    if a > -PI && a <= PI {
        return a;
    }
    let r = (a + PI).rem_euclid(2.0 * PI) - PI; // in [−π, π)
    if r <= -PI {
        r + 2.0 * PI
    } else {
        r
    }
}

/// Shortest signed difference `a − b`, wrapped to (−π, π].
#[inline]
pub fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_pi(a - b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_half_open_interval() {
        assert_eq!(wrap_pi(PI), PI);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-15);
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.25 + 8.0 * PI) - 0.25).abs() < 1e-12);
        assert!(wrap_pi(f64::NAN).is_nan());
        for i in -1000..1000 {
            let a = i as f64 * 0.0371;
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI);
            assert!(((a - w) / (2.0 * PI)).round() * 2.0 * PI - (a - w) < 1e-9);
        }
    }

    #[test]
    fn heading_near_180_is_short_way() {
        let d = angle_diff(179f64.to_radians(), (-179f64).to_radians());
        assert!((d - (-2f64).to_radians()).abs() < 1e-12);
    }
}
