//! RANSAC plane detection with the semantics of PCL's `SACMODEL_PLANE` +
//! `SAC_RANSAC` (`pcl::SACSegmentation`): random minimal samples of three
//! points, inliers within a distance threshold, the best model kept, the
//! iteration count shrinking adaptively to reach a success probability,
//! and (as `setOptimizeCoefficients(true)`, PCL's default) a least-squares
//! refit of the coefficients on the inliers.
//!
//! One addition for speed on large clouds, off unless asked for: a
//! hypothesis may be scored on a fixed random subset of the points
//! ([`RansacOptions::max_scored_points`]); the inliers of the winner are
//! then selected among all points.

use nalgebra::Point3;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::plane::Plane;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacOptions {
    /// Inlier band: |distance to the plane| ≤ this, in the points' unit.
    pub distance_threshold: f64,
    /// Upper bound on hypotheses (PCL's `setMaxIterations`).
    pub max_iterations: usize,
    /// Stop once a better model is this unlikely (PCL's `setProbability`).
    pub probability: f64,
    pub seed: u64,
    /// Score hypotheses on at most this many points (`None`: all).
    pub max_scored_points: Option<usize>,
    /// Refit the winner on its inliers by least squares.
    pub optimize_coefficients: bool,
}

impl RansacOptions {
    /// PCL's defaults with the given threshold: 50 iterations,
    /// probability 0.99, coefficients refitted.
    pub fn pcl(distance_threshold: f64) -> RansacOptions {
        RansacOptions {
            distance_threshold,
            max_iterations: 50,
            probability: 0.99,
            seed: 0,
            max_scored_points: None,
            optimize_coefficients: true,
        }
    }
}

/// The plane found and the indices of its inliers (into the input).
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneModel {
    pub plane: Plane,
    pub inliers: Vec<usize>,
    /// Hypotheses drawn.
    pub iterations: usize,
}

/// The best plane of `points`, or `None` for fewer than three points or
/// no non-degenerate sample.
pub fn ransac_plane(points: &[Point3<f64>], options: &RansacOptions) -> Option<PlaneModel> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(options.seed);
    let scored: Vec<Point3<f64>> = match options.max_scored_points {
        Some(limit) if limit < n => (0..limit).map(|_| points[rng.random_range(0..n)]).collect(),
        _ => points.to_vec(),
    };
    let threshold = options.distance_threshold;
    let log_probability = (1.0 - options.probability).ln();
    let mut best: Option<(Plane, usize)> = None;
    let mut k = 1.0f64;
    let mut iterations = 0usize;
    let mut skipped = 0usize;
    let max_skip = options.max_iterations.saturating_mul(10).max(1);
    while (iterations as f64) < k && skipped < max_skip {
        let a = rng.random_range(0..n);
        let b = rng.random_range(0..n);
        let c = rng.random_range(0..n);
        let model = if a == b || b == c || a == c {
            None
        } else {
            Plane::through(&points[a], &points[b], &points[c])
        };
        let Some(plane) = model else {
            skipped += 1;
            continue;
        };
        let count = count_within(&plane, &scored, threshold);
        if best.is_none_or(|(_, c)| count > c) {
            best = Some((plane, count));
            let w = count as f64 / scored.len() as f64;
            let p_no_outliers = (1.0 - w.powi(3)).clamp(f64::EPSILON, 1.0 - f64::EPSILON);
            k = log_probability / p_no_outliers.ln();
        }
        iterations += 1;
        if iterations >= options.max_iterations {
            break;
        }
    }
    let (mut plane, _) = best?;
    let mut inliers = select_within(&plane, points, threshold);
    if options.optimize_coefficients {
        if let Some(refit) =
            Plane::least_squares(inliers.iter().map(|&i| &points[i]), Some(&plane.normal))
        {
            plane = refit;
        }
        // PCL keeps the inliers of the sampled model; the refit model's
        // are the ones a user of the coefficients expects.
        inliers = select_within(&plane, points, threshold);
    }
    Some(PlaneModel {
        plane,
        inliers,
        iterations,
    })
}

fn count_within(plane: &Plane, points: &[Point3<f64>], threshold: f64) -> usize {
    let [a, b, c, d] = plane.coefficients();
    points
        .iter()
        .filter(|p| (a * p.x + b * p.y + c * p.z + d).abs() <= threshold)
        .count()
}

/// Indices of the points within `threshold` of the plane.
pub fn select_within(plane: &Plane, points: &[Point3<f64>], threshold: f64) -> Vec<usize> {
    points
        .iter()
        .enumerate()
        .filter(|(_, p)| plane.signed_distance(p).abs() <= threshold)
        .map(|(i, _)| i)
        .collect()
}

/// Sequential extraction: the largest plane, its inliers removed, again,
/// until `max_planes` are found or the best has fewer than `min_inliers`.
/// Inlier indices refer to `points`.
pub fn extract_planes(
    points: &[Point3<f64>],
    options: &RansacOptions,
    max_planes: usize,
    min_inliers: usize,
) -> Vec<PlaneModel> {
    let mut remaining: Vec<usize> = (0..points.len()).collect();
    let mut found = Vec::new();
    for round in 0..max_planes {
        let subset: Vec<Point3<f64>> = remaining.iter().map(|&i| points[i]).collect();
        let round_options = RansacOptions {
            seed: options.seed.wrapping_add(round as u64),
            ..*options
        };
        let Some(model) = ransac_plane(&subset, &round_options) else {
            break;
        };
        if model.inliers.len() < min_inliers.max(3) {
            break;
        }
        let mut taken = vec![false; subset.len()];
        for &i in &model.inliers {
            taken[i] = true;
        }
        let inliers = model.inliers.iter().map(|&i| remaining[i]).collect();
        remaining = remaining
            .iter()
            .zip(&taken)
            .filter(|(_, t)| !**t)
            .map(|(&i, _)| i)
            .collect();
        found.push(PlaneModel { inliers, ..model });
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A noisy plane z = 0.2x − 0.1y + 3 among uniform outliers, from a
    /// fixed generator.
    fn plane_with_outliers() -> Vec<Point3<f64>> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let mut pts = Vec::new();
        for _ in 0..3000 {
            let x: f64 = rng.random_range(-5.0..5.0);
            let y: f64 = rng.random_range(-5.0..5.0);
            let noise: f64 = rng.random_range(-0.01..0.01);
            pts.push(Point3::new(x, y, 0.2 * x - 0.1 * y + 3.0 + noise));
        }
        for _ in 0..2000 {
            pts.push(Point3::new(
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..10.0),
            ));
        }
        pts
    }

    #[test]
    fn finds_the_plane_among_outliers() {
        let pts = plane_with_outliers();
        let model = ransac_plane(&pts, &RansacOptions::pcl(0.02)).unwrap();
        let expected = Vector3::new(-0.2, 0.1, 1.0).normalize();
        assert!(
            model.plane.normal.dot(&expected).abs() > 0.9999,
            "{model:?}"
        );
        // The 3000 plane points and the few outliers that fall in the band.
        assert!(
            (3000..3100).contains(&model.inliers.len()),
            "{}",
            model.inliers.len()
        );
        // Adaptive: with 60 % inliers far fewer than 50 hypotheses suffice.
        assert!(model.iterations < 50, "{}", model.iterations);
    }

    #[test]
    fn same_seed_same_result_and_subset_scoring_agrees() {
        let pts = plane_with_outliers();
        let options = RansacOptions::pcl(0.02);
        assert_eq!(ransac_plane(&pts, &options), ransac_plane(&pts, &options));
        let sub = RansacOptions {
            max_scored_points: Some(500),
            ..options
        };
        let a = ransac_plane(&pts, &options).unwrap();
        let b = ransac_plane(&pts, &sub).unwrap();
        assert!(a.plane.normal.dot(&b.plane.normal).abs() > 0.9999);
    }

    #[test]
    fn extraction_stops_when_planes_run_out() {
        let pts = plane_with_outliers();
        let planes = extract_planes(&pts, &RansacOptions::pcl(0.02), 5, 500);
        assert_eq!(planes.len(), 1, "only one plane has 500 inliers");
        assert!(ransac_plane(&pts[..2], &RansacOptions::pcl(0.02)).is_none());
    }
}
