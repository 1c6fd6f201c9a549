//! A plane `n·p + offset = 0` with unit normal, and its least-squares fit.

use nalgebra::{Matrix3, Point3, SymmetricEigen, UnitVector3, Vector3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub normal: UnitVector3<f64>,
    /// `d` of `a x + b y + c z + d = 0`, in the points' unit.
    pub offset: f64,
}

impl Plane {
    /// The plane through three points; `None` when they are (nearly)
    /// collinear.
    pub fn through(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Option<Plane> {
        let ab = b - a;
        let ac = c - a;
        let n = ab.cross(&ac);
        let scale = ab.norm() * ac.norm();
        if scale.is_nan() || scale <= 0.0 || n.norm() <= 1e-9 * scale {
            return None;
        }
        let normal = UnitVector3::new_normalize(n);
        Some(Plane {
            normal,
            offset: -normal.dot(&a.coords),
        })
    }

    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.offset
    }

    pub fn flipped(&self) -> Plane {
        Plane {
            normal: -self.normal,
            offset: -self.offset,
        }
    }

    /// The same plane with its normal toward `p` (on the positive side).
    pub fn facing(&self, p: &Point3<f64>) -> Plane {
        if self.signed_distance(p) < 0.0 {
            self.flipped()
        } else {
            *self
        }
    }

    /// `[a, b, c, d]`.
    pub fn coefficients(&self) -> [f64; 4] {
        [self.normal.x, self.normal.y, self.normal.z, self.offset]
    }

    /// The angle between the two planes in degrees, 0..=90.
    pub fn angle_deg(&self, other: &Plane) -> f64 {
        self.normal
            .dot(&other.normal)
            .abs()
            .min(1.0)
            .acos()
            .to_degrees()
    }

    /// The orthogonal least-squares plane of the points (smallest
    /// eigenvector of their scatter about the centroid), with its normal
    /// oriented like `hint` when given. `None` for fewer than three points
    /// or points on a line.
    pub fn least_squares<'a>(
        points: impl IntoIterator<Item = &'a Point3<f64>>,
        hint: Option<&Vector3<f64>>,
    ) -> Option<Plane> {
        let pts: Vec<&Point3<f64>> = points.into_iter().collect();
        if pts.len() < 3 {
            return None;
        }
        let n = pts.len() as f64;
        let centroid = pts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
        let mut scatter = Matrix3::zeros();
        for p in &pts {
            let d = p.coords - centroid;
            scatter += d * d.transpose();
        }
        let eigen = SymmetricEigen::new(scatter / n);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
        // Points on a line: the two smallest spreads are both ~0.
        if eigen.eigenvalues[order[1]] <= 1e-12 * eigen.eigenvalues[order[2]].max(1e-300) {
            return None;
        }
        let mut normal: Vector3<f64> = eigen.eigenvectors.column(order[0]).into_owned();
        if let Some(h) = hint
            && normal.dot(h) < 0.0
        {
            normal = -normal;
        }
        let normal = UnitVector3::new_normalize(normal);
        Some(Plane {
            normal,
            offset: -normal.dot(&centroid),
        })
    }

    /// The point common to three planes; `None` when two are parallel.
    pub fn intersection(a: &Plane, b: &Plane, c: &Plane) -> Option<Point3<f64>> {
        let m = Matrix3::from_rows(&[
            a.normal.transpose(),
            b.normal.transpose(),
            c.normal.transpose(),
        ]);
        let rhs = Vector3::new(-a.offset, -b.offset, -c.offset);
        if m.determinant().abs() < 1e-6 {
            return None;
        }
        m.lu().solve(&rhs).map(Point3::from)
    }
}

/// Root mean square of the points' distances to the plane.
pub fn rms_distance<'a>(plane: &Plane, points: impl IntoIterator<Item = &'a Point3<f64>>) -> f64 {
    let (sum, n) = points.into_iter().fold((0.0, 0usize), |(s, n), p| {
        (s + plane.signed_distance(p).powi(2), n + 1)
    });
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_points_and_least_squares_agree_on_an_exact_plane() {
        let plane = Plane {
            normal: UnitVector3::new_normalize(Vector3::new(1.0, -2.0, 3.0)),
            offset: -5.0,
        };
        // Points of the plane: p = q − (n·q + d)n for grid points q.
        let pts: Vec<Point3<f64>> = (0..100)
            .map(|i| {
                let q = Point3::new((i % 10) as f64, (i / 10) as f64, 0.3 * i as f64);
                q - plane.normal.into_inner() * plane.signed_distance(&q)
            })
            .collect();
        let a = Plane::through(&pts[0], &pts[13], &pts[57]).unwrap();
        let b = Plane::least_squares(&pts, Some(&plane.normal)).unwrap();
        for fit in [
            a.facing(&Point3::from(plane.normal.into_inner() * 100.0)),
            b,
        ] {
            assert!((fit.normal.into_inner() - plane.normal.into_inner()).norm() < 1e-9);
            assert!((fit.offset - plane.offset).abs() < 1e-9);
        }
        assert!(rms_distance(&b, &pts) < 1e-9);
        assert!(Plane::through(&pts[0], &pts[0], &pts[5]).is_none());
    }

    #[test]
    fn three_axis_planes_meet_at_their_corner() {
        let corner = Point3::new(10.0, -20.0, 30.0);
        let plane = |n: Vector3<f64>| Plane {
            normal: UnitVector3::new_normalize(n),
            offset: -n.normalize().dot(&corner.coords),
        };
        let p = Plane::intersection(
            &plane(Vector3::x()),
            &plane(Vector3::new(0.0, 1.0, 0.1)),
            &plane(Vector3::z()),
        )
        .unwrap();
        assert!((p - corner).norm() < 1e-9);
        assert!((plane(Vector3::x()).angle_deg(&plane(-Vector3::y())) - 90.0).abs() < 1e-9);
    }
}
