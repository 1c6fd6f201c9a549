//! From a camera's points to its pose: candidate planes, the floor and the
//! two boards chosen by the geometry they must have, which board is which,
//! the paper's orthogonalisation and the joint refinement.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Rotation3, Translation3, UnitQuaternion, UnitVector3,
    Vector3, Vector6,
};
use pcs_geometry::CameraPose;

use crate::CalibrateError;
use crate::plane::Plane;
use crate::ransac::{PlaneModel, RansacOptions, extract_planes};

/// Which of the field's three planes a detected plane is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The field's xy plane.
    Floor,
    /// The board standing in the field's xz plane (y = 0): extending along
    /// +x as documented, either way with a quadrant given.
    XzBoard,
    /// The board standing in the field's yz plane (x = 0): extending along
    /// +y as documented, either way with a quadrant given.
    YzBoard,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Floor, Role::XzBoard, Role::YzBoard];

    pub fn name(self) -> &'static str {
        match self {
            Role::Floor => "floor",
            Role::XzBoard => "xz board",
            Role::YzBoard => "yz board",
        }
    }

    /// The field axis normal to the plane: its residual is this coordinate.
    pub fn axis(self) -> usize {
        match self {
            Role::Floor => 2,
            Role::XzBoard => 1,
            Role::YzBoard => 0,
        }
    }
}

/// The quadrant the camera stands in, counted as usual: 1 is x > 0, y > 0,
/// 2 is x < 0, y > 0, 3 is x < 0, y < 0, 4 is x > 0, y < 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Quadrant(pub u8);

impl Quadrant {
    pub fn new(q: u8) -> Result<Quadrant, String> {
        if (1..=4).contains(&q) {
            Ok(Quadrant(q))
        } else {
            Err(format!("quadrant {q} does not exist: quadrants are 1 to 4"))
        }
    }

    /// Signs of x and y in this quadrant.
    pub fn signs(self) -> (f64, f64) {
        match self.0 {
            1 => (1.0, 1.0),
            2 => (-1.0, 1.0),
            3 => (-1.0, -1.0),
            _ => (1.0, -1.0),
        }
    }

    /// The quadrant of a field position; `None` on an axis.
    pub fn of(p: &Point3<f64>) -> Option<Quadrant> {
        match (p.x.partial_cmp(&0.0)?, p.y.partial_cmp(&0.0)?) {
            (std::cmp::Ordering::Greater, std::cmp::Ordering::Greater) => Some(Quadrant(1)),
            (std::cmp::Ordering::Less, std::cmp::Ordering::Greater) => Some(Quadrant(2)),
            (std::cmp::Ordering::Less, std::cmp::Ordering::Less) => Some(Quadrant(3)),
            (std::cmp::Ordering::Greater, std::cmp::Ordering::Less) => Some(Quadrant(4)),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrateOptions {
    /// Plane detection; the threshold is in millimetres (the paper: 50).
    pub ransac: RansacOptions,
    /// Planes extracted before choosing the three (walls, boxes and goals
    /// are planes too).
    pub max_planes: usize,
    /// Smallest plane considered.
    pub min_inliers: usize,
    /// How far from 90° two of the three planes may be to be considered.
    pub max_perpendicular_error_deg: f64,
    /// Each of the three planes must have points this close to the point
    /// where they meet (boards stand on the corner; a wall does not).
    pub corner_radius_mm: f64,
    /// Given: which board is which and the normals' signs from it (the
    /// paper's rule), whatever way the boards extend. Otherwise from the
    /// documented layout: the xz board extends from the corner along +x,
    /// the yz board along +y.
    pub quadrant: Option<Quadrant>,
    /// Joint least-squares refinement of the pose on all three planes'
    /// points; off, the pose is the paper's (equations 8–10).
    pub refine: bool,
    /// Narrowest inlier band of the refinement, mm.
    pub min_band_mm: f64,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            ransac: RansacOptions {
                distance_threshold: 50.0,
                max_iterations: 2000,
                probability: 0.9999,
                seed: 1,
                max_scored_points: Some(30_000),
                optimize_coefficients: true,
            },
            max_planes: 8,
            min_inliers: 150,
            max_perpendicular_error_deg: 10.0,
            corner_radius_mm: 250.0,
            quadrant: None,
            refine: true,
            min_band_mm: 3.0,
        }
    }
}

/// One of the three planes as finally fitted.
#[derive(Clone, Debug, PartialEq)]
pub struct FoundPlane {
    pub role: Role,
    /// Least-squares plane of the inliers alone, camera frame (mm), normal
    /// along the field axis it stands for.
    pub plane: Plane,
    /// Indices into the input points.
    pub inliers: Vec<usize>,
    /// RMS distance of the inliers to the plane of the solved pose, mm.
    pub rms_mm: f64,
    /// Inliers RANSAC gave it (50 mm band).
    pub ransac_inliers: usize,
}

/// The solved calibration before reporting.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    pub pose: CameraPose,
    /// Floor, xz board, yz board.
    pub planes: [FoundPlane; 3],
    /// Planes considered: extracted by RANSAC and proposed by geometry.
    pub planes_extracted: usize,
    /// How the normal signs were chosen.
    pub quadrant_source: QuadrantSource,
    pub refinement_iterations: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QuadrantSource {
    /// The paper's sign rule on the given quadrant.
    Given,
    /// From the boards extending into +x and +y from the corner.
    BoardLayout,
}

/// The three candidates taken, floor normal toward the camera.
struct Triple {
    floor: usize,
    a: usize,
    b: usize,
    floor_plane: Plane,
    corner: Point3<f64>,
}

/// The pose of the camera whose points (camera frame, mm) show the floor
/// and the two boards.
pub fn solve(
    points: &[Point3<f64>],
    options: &CalibrateOptions,
) -> Result<Solution, CalibrateError> {
    if points.len() < 3 {
        return Err(CalibrateError::Empty(points.len()));
    }
    let extracted = extract_planes(
        points,
        &options.ransac,
        options.max_planes,
        options.min_inliers,
    );
    let mut candidates: Vec<PlaneModel> = extracted
        .iter()
        .filter_map(|m| clean(points, m, options))
        .collect();
    // Always: a chance triple of free planes can look valid while the real
    // board is only a strip that free RANSAC missed.
    let completions = complete(points, &candidates, options);
    candidates.extend(completions);
    let triple = choose_triple(points, &candidates, options)?;
    let (xz, yz, x_axis) = assign_boards(points, &candidates, &triple, options)?;

    // Least-squares planes of the RANSAC inliers, oriented as the field axes.
    let up = triple.floor_plane.normal.into_inner();
    let y_axis = up.cross(&x_axis);
    let fit = |idx: usize, hint: &Vector3<f64>| {
        Plane::least_squares(
            candidates[idx].inliers.iter().map(|&i| &points[i]),
            Some(hint),
        )
        .unwrap_or(candidates[idx].plane)
    };
    let floor_ls = fit(triple.floor, &up);
    let xz_ls = fit(xz, &y_axis);
    let yz_ls = fit(yz, &x_axis);

    let corner = Plane::intersection(&floor_ls, &xz_ls, &yz_ls).unwrap_or(triple.corner);
    let mut field_from_camera = paper_pose(&floor_ls, &yz_ls, &corner).field_from_camera;

    let pool: Vec<usize> = {
        let mut v: Vec<usize> = [triple.floor, xz, yz]
            .iter()
            .flat_map(|&c| candidates[c].inliers.iter().copied())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let threshold = options.ransac.distance_threshold;
    let (sets, iterations) = if options.refine {
        refine(
            points,
            &pool,
            &mut field_from_camera,
            threshold,
            options.min_band_mm,
        )
    } else {
        (
            assign(points, &pool, &field_from_camera, [threshold / 2.0; 3]),
            0,
        )
    };

    let hints = [up, y_axis, x_axis];
    let ransac_counts = [triple.floor, xz, yz].map(|c| candidates[c].inliers.len());
    let mut planes = Vec::with_capacity(3);
    for (k, inliers) in sets.into_iter().enumerate() {
        let role = Role::ALL[k];
        let Some(plane) =
            Plane::least_squares(inliers.iter().map(|&i| &points[i]), Some(&hints[k]))
        else {
            return Err(CalibrateError::PlaneLost {
                role: role.name(),
                inliers: inliers.len(),
            });
        };
        let rms_mm = rms_along(points, &inliers, &field_from_camera, role.axis());
        planes.push(FoundPlane {
            role,
            plane,
            inliers,
            rms_mm,
            ransac_inliers: ransac_counts[k],
        });
    }
    let planes: [FoundPlane; 3] = planes.try_into().expect("one plane per role");
    Ok(Solution {
        pose: CameraPose { field_from_camera },
        planes,
        planes_extracted: candidates.len(),
        quadrant_source: if options.quadrant.is_some() {
            QuadrantSource::Given
        } else {
            QuadrantSource::BoardLayout
        },
        refinement_iterations: iterations,
    })
}

/// The part of a RANSAC plane that is one surface: a 50 mm band also takes
/// in whatever else happens to lie near the plane (clutter, goal parts),
/// which tilts a least-squares fit. Narrow the band about the refit
/// plane, then keep the largest spatially connected patch.
pub(crate) fn clean(
    points: &[Point3<f64>],
    model: &PlaneModel,
    options: &CalibrateOptions,
) -> Option<PlaneModel> {
    let threshold = options.ransac.distance_threshold;
    let mut plane = model.plane;
    let mut inliers = model.inliers.clone();
    for _ in 0..4 {
        inliers = largest_patch(points, &inliers, threshold);
        let refit = Plane::least_squares(inliers.iter().map(|&i| &points[i]), Some(&plane.normal))?;
        let rms = crate::plane::rms_distance(&refit, inliers.iter().map(|&i| &points[i]));
        let band = (3.0 * rms).clamp(options.min_band_mm, threshold);
        plane = refit;
        inliers = model
            .inliers
            .iter()
            .copied()
            .filter(|&i| plane.signed_distance(&points[i]).abs() <= band)
            .collect();
    }
    let inliers = largest_patch(points, &inliers, threshold);
    (inliers.len() >= options.min_inliers.max(3)).then_some(PlaneModel {
        plane,
        inliers,
        iterations: model.iterations,
    })
}

/// The points of the largest connected patch (cells of `cell_mm`, each
/// touching its 26 neighbours).
fn largest_patch(points: &[Point3<f64>], set: &[usize], cell_mm: f64) -> Vec<usize> {
    patches(points, set, cell_mm)
        .into_iter()
        .next()
        .unwrap_or_default()
}

/// The connected patches of the set, largest first.
fn patches(points: &[Point3<f64>], set: &[usize], cell_mm: f64) -> Vec<Vec<usize>> {
    use std::collections::HashMap;
    let key = |p: &Point3<f64>| {
        let c = |v: f64| (v / cell_mm).floor() as i32;
        (c(p.x), c(p.y), c(p.z))
    };
    let mut cells: HashMap<(i32, i32, i32), (Vec<usize>, usize)> = HashMap::new();
    for &i in set {
        cells
            .entry(key(&points[i]))
            .or_insert_with(|| (Vec::new(), usize::MAX))
            .0
            .push(i);
    }
    let keys: Vec<_> = cells.keys().copied().collect();
    let mut sizes = Vec::new();
    for start in keys {
        if cells[&start].1 != usize::MAX {
            continue;
        }
        let label = sizes.len();
        let mut size = 0;
        let mut stack = vec![start];
        if let Some(c) = cells.get_mut(&start) {
            c.1 = label;
        }
        while let Some((x, y, z)) = stack.pop() {
            size += cells[&(x, y, z)].0.len();
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n = (x + dx, y + dy, z + dz);
                        if let Some(c) = cells.get_mut(&n)
                            && c.1 == usize::MAX
                        {
                            c.1 = label;
                            stack.push(n);
                        }
                    }
                }
            }
        }
        sizes.push(size);
    }
    let mut out: Vec<Vec<usize>> = vec![Vec::new(); sizes.len()];
    for (ids, label) in cells.into_values() {
        out[label].extend(ids);
    }
    for p in &mut out {
        p.sort_unstable();
    }
    out.sort_by_key(|p| std::cmp::Reverse(p.len()));
    out
}

/// Planes proposed by the geometry: for a floor and a board perpendicular
/// to it, the other board's normal is fixed (perpendicular to both), so
/// only its offset is searched, among the points above the floor. This
/// finds a board that shows only a strip (seen over the other board) which
/// free RANSAC, left with few points, loses to chance alignments.
/// How far from a board's end the other board's plane is looked for, mm.
const END_SEARCH_MM: f64 = 300.0;

fn complete(
    points: &[Point3<f64>],
    candidates: &[PlaneModel],
    options: &CalibrateOptions,
) -> Vec<PlaneModel> {
    let threshold = options.ransac.distance_threshold;
    let tol = options.max_perpendicular_error_deg;
    let mut used = vec![false; points.len()];
    let mut proposals: Vec<PlaneModel> = Vec::new();
    let camera = Point3::origin();
    let largest = candidates
        .iter()
        .map(|c| c.inliers.len())
        .max()
        .unwrap_or(0);
    for (f, floor) in candidates.iter().enumerate() {
        if floor.inliers.len() * 3 < largest {
            continue;
        }
        let floor_plane = floor.plane.facing(&camera);
        for (a, board) in candidates.iter().enumerate() {
            if a == f || perpendicular_error(&floor_plane, &board.plane) > tol {
                continue;
            }
            let normal = floor_plane.normal.cross(&board.plane.normal);
            if normal.norm() < 1e-6 {
                continue;
            }
            let normal = UnitVector3::new_normalize(normal);
            used.iter_mut().for_each(|u| *u = false);
            // Planes already found with this normal (walls, goal backs)
            // would win every window: leave them out.
            let parallel = candidates
                .iter()
                .filter(|c| c.plane.normal.dot(&normal).abs() > 5f64.to_radians().cos());
            for c in [floor, board].into_iter().chain(parallel) {
                for &i in &c.inliers {
                    used[i] = true;
                }
            }
            let mut values: Vec<(f64, usize)> = points
                .iter()
                .enumerate()
                .filter(|(i, p)| !used[*i] && floor_plane.signed_distance(p) > threshold)
                .map(|(i, p)| (normal.dot(&p.coords), i))
                .collect();
            values.sort_by(|x, y| x.0.total_cmp(&y.0));
            // The other board's normal runs along this board's foot, so its
            // offset is where this board ends on one side or the other:
            // search near both ends only (clutter elsewhere outnumbers a
            // strip of board).
            let mut along: Vec<f64> = board
                .inliers
                .iter()
                .map(|&i| normal.dot(&points[i].coords))
                .collect();
            along.sort_by(f64::total_cmp);
            let ends = [
                along[along.len() / 100],
                along[along.len() - 1 - along.len() / 100],
            ];
            for end in ends {
                let first = values.partition_point(|v| v.0 < end - END_SEARCH_MM);
                let last = values.partition_point(|v| v.0 <= end + END_SEARCH_MM);
                let window = &values[first..last];
                let (mut best, mut best_n, mut lo) = (None, 0usize, 0usize);
                for hi in 0..window.len() {
                    while window[hi].0 - window[lo].0 > 2.0 * threshold {
                        lo += 1;
                    }
                    if hi + 1 - lo > best_n {
                        best_n = hi + 1 - lo;
                        best = Some((lo, hi));
                    }
                }
                let Some((lo, hi)) = best else { continue };
                if best_n < options.min_inliers {
                    continue;
                }
                let mid = (window[lo].0 + window[hi].0) / 2.0;
                let band: Vec<usize> = window[lo..=hi].iter().map(|v| v.1).collect();
                // Clutter cut by the same slab forms patches of its own.
                for patch in patches(points, &band, threshold).into_iter().take(4) {
                    if patch.len() < options.min_inliers {
                        break;
                    }
                    let model = PlaneModel {
                        plane: Plane {
                            normal,
                            offset: -mid,
                        },
                        inliers: patch,
                        iterations: 0,
                    };
                    let Some(model) = clean(points, &model, options) else {
                        continue;
                    };
                    let duplicate = candidates.iter().chain(&proposals).any(|c| {
                        c.plane.angle_deg(&model.plane) < 2.0
                            && (c.plane.signed_distance(&points[model.inliers[0]])).abs()
                                < threshold
                    });
                    if !duplicate {
                        proposals.push(model);
                    }
                }
            }
        }
    }
    proposals
}

/// A board stands on the corner and extends from it to one side along its
/// foot on the floor: at least 90 % of its points on that side, 100 mm
/// out on average. Rejects the curtains of mixed pixels hanging off a
/// board's vertical edge, which are perpendicular to it and to the floor
/// too but straddle the edge.
fn one_sided(
    points: &[Point3<f64>],
    board: &PlaneModel,
    floor: &Plane,
    corner: &Point3<f64>,
    threshold: f64,
) -> bool {
    let foot = floor.normal.cross(&board.plane.normal).normalize();
    let along: Vec<f64> = board
        .inliers
        .iter()
        .map(|&i| (points[i] - corner).dot(&foot))
        .collect();
    let n = along.len().max(1) as f64;
    let positive = along.iter().filter(|&&v| v > -threshold).count() as f64 / n;
    let negative = along.iter().filter(|&&v| v < threshold).count() as f64 / n;
    let mean = along.iter().sum::<f64>() / n;
    positive.max(negative) >= 0.9 && mean.abs() >= MIN_EXTENSION_MM
}

/// How far a board's points must reach out from the corner on average.
const MIN_EXTENSION_MM: f64 = 100.0;

fn perpendicular_error(a: &Plane, b: &Plane) -> f64 {
    (90.0 - a.angle_deg(b)).abs()
}

/// Inliers within `r` of the segment from `corner` up `height` along `up`
/// (height 0: of the corner point).
fn near_count(
    points: &[Point3<f64>],
    inliers: &[usize],
    corner: &Point3<f64>,
    up: &Vector3<f64>,
    height: f64,
    r: f64,
) -> usize {
    let r2 = r * r;
    inliers
        .iter()
        .filter(|&&i| {
            let d = points[i] - corner;
            let t = d.dot(up).clamp(0.0, height);
            (d - up * t).norm_squared() <= r2
        })
        .count()
}

/// Boards are checked against the edge where they meet, up to this height:
/// a board seen over the top of the other shows only its upper part.
const EDGE_HEIGHT_MM: f64 = 1500.0;

fn describe(candidates: &[PlaneModel]) -> String {
    candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let n = c.plane.normal;
            format!(
                "#{} {} inliers, normal ({:.2}, {:.2}, {:.2})",
                i + 1,
                c.inliers.len(),
                n.x,
                n.y,
                n.z
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The floor and two boards: mutually perpendicular, boards on the camera's
/// side of the floor, all three reaching the point where they meet; the
/// largest such triple.
fn choose_triple(
    points: &[Point3<f64>],
    candidates: &[PlaneModel],
    options: &CalibrateOptions,
) -> Result<Triple, CalibrateError> {
    let camera = Point3::origin();
    let found = describe(candidates);
    match candidates.len() {
        0 => {
            return Err(CalibrateError::MissingPlanes(format!(
                "no plane with at least {} points among {} points: floor and both boards missing",
                options.min_inliers,
                points.len()
            )));
        }
        1 => {
            return Err(CalibrateError::MissingPlanes(format!(
                "only one plane found ({found}): both boards missing"
            )));
        }
        2 => {
            let angle = candidates[0].plane.angle_deg(&candidates[1].plane);
            return Err(CalibrateError::MissingPlanes(format!(
                "only two planes found ({found}; {angle:.1}° apart): the second board is missing \
                 (out of view, hidden, or fewer than {} points)",
                options.min_inliers
            )));
        }
        _ => {}
    }
    let tol = options.max_perpendicular_error_deg;
    let threshold = options.ransac.distance_threshold;
    let mut best: Option<(usize, Triple)> = None;
    // The nearest miss, for the error: the triple that got furthest
    // through the tests (then the largest), and why it failed.
    let mut nearest: Option<(f64, String)> = None;
    let mut miss = |rank: f64, msg: String| {
        if nearest.as_ref().is_none_or(|(r, _)| rank > *r) {
            nearest = Some((rank, msg));
        }
    };
    const STAGE: f64 = 1e9;
    // The floor is large: nothing else on a field covers as much of the
    // view (a wall behind may come close, and fails the other tests).
    let largest = candidates
        .iter()
        .map(|c| c.inliers.len())
        .max()
        .unwrap_or(0);
    let floors: Vec<usize> = (0..candidates.len())
        .filter(|&f| candidates[f].inliers.len() * 3 >= largest)
        .collect();
    for &f in &floors {
        let floor_plane = candidates[f].plane.facing(&camera);
        for a in 0..candidates.len() {
            for b in a + 1..candidates.len() {
                if a == f || b == f {
                    continue;
                }
                let (pa, pb) = (&candidates[a].plane, &candidates[b].plane);
                let errors = [
                    perpendicular_error(&floor_plane, pa),
                    perpendicular_error(&floor_plane, pb),
                    perpendicular_error(pa, pb),
                ];
                let worst = errors.iter().cloned().fold(0.0, f64::max);
                let size = (candidates[f].inliers.len()
                    + candidates[a].inliers.len()
                    + candidates[b].inliers.len()) as f64;
                let names = format!("planes #{} (floor), #{} and #{}", f + 1, a + 1, b + 1);
                if worst > tol {
                    miss(
                        -worst,
                        format!(
                            "{names} are not perpendicular: angles {:.1}°, {:.1}°, {:.1}° \
                             (each must be within {tol}° of 90°)",
                            90.0 - errors[0],
                            90.0 - errors[1],
                            90.0 - errors[2]
                        ),
                    );
                    continue;
                }
                let above = |c: usize| {
                    let inl = &candidates[c].inliers;
                    let ok = inl
                        .iter()
                        .filter(|&&i| floor_plane.signed_distance(&points[i]) >= -threshold)
                        .count();
                    ok as f64 >= 0.9 * inl.len() as f64
                };
                if !above(a) || !above(b) {
                    miss(
                        STAGE + size,
                        format!("{names}: the boards are not above the floor"),
                    );
                    continue;
                }
                let Some(corner) = Plane::intersection(&floor_plane, pa, pb) else {
                    continue;
                };
                let up = floor_plane.normal.into_inner();
                let far: Vec<usize> = [f, a, b]
                    .into_iter()
                    .filter(|&c| {
                        let height = if c == f { 0.0 } else { EDGE_HEIGHT_MM };
                        let r = options.corner_radius_mm;
                        near_count(points, &candidates[c].inliers, &corner, &up, height, r) < 3
                    })
                    .collect();
                let lopsided: Vec<usize> = [a, b]
                    .into_iter()
                    .filter(|&c| {
                        !one_sided(points, &candidates[c], &floor_plane, &corner, threshold)
                    })
                    .collect();
                if !lopsided.is_empty() && far.is_empty() && corner.z > 0.0 {
                    miss(
                        3.0 * STAGE + size,
                        format!(
                            "{names} meet in a point, but plane(s) {} do not extend from it to one \
                             side as a board standing on the corner does",
                            lopsided
                                .iter()
                                .map(|c| format!("#{}", c + 1))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    );
                    continue;
                }
                if corner.z <= 0.0 || !far.is_empty() {
                    miss(
                        2.0 * STAGE + size,
                        format!(
                            "{names} are perpendicular but do not form the corner: they meet at \
                             ({:.0}, {:.0}, {:.0}) mm in the camera frame, farther than {} mm from \
                             the points of plane(s) {}",
                            corner.x,
                            corner.y,
                            corner.z,
                            options.corner_radius_mm,
                            far.iter()
                                .map(|c| format!("#{}", c + 1))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    );
                    continue;
                }
                let score = candidates[f].inliers.len()
                    + candidates[a].inliers.len()
                    + candidates[b].inliers.len();
                if best.as_ref().is_none_or(|(s, _)| score > *s) {
                    best = Some((
                        score,
                        Triple {
                            floor: f,
                            a,
                            b,
                            floor_plane,
                            corner,
                        },
                    ));
                }
            }
        }
    }
    best.map(|(_, t)| t).ok_or_else(|| {
        let why = nearest.map(|(_, m)| m).unwrap_or_default();
        CalibrateError::NoCorner(format!("{why}; planes found: {found}"))
    })
}

/// Which board is which, and the field x axis (camera frame). With a
/// quadrant, the paper's rule, whatever way the boards extend; without,
/// the documented layout (the xz board extends from the corner along +x,
/// the yz board along +y).
fn assign_boards(
    points: &[Point3<f64>],
    candidates: &[PlaneModel],
    t: &Triple,
    options: &CalibrateOptions,
) -> Result<(usize, usize, Vector3<f64>), CalibrateError> {
    if let Some(q) = options.quadrant {
        return sign_rule(candidates, t, q);
    }
    let up = t.floor_plane.normal.into_inner();
    // Where a board extends along its foot line, from the corner (mm).
    let extension = |c: usize| -> Vector3<f64> {
        let foot = up.cross(&candidates[c].plane.normal).normalize();
        let inl = &candidates[c].inliers;
        let mean = inl
            .iter()
            .map(|&i| (points[i] - t.corner).dot(&foot))
            .sum::<f64>()
            / inl.len().max(1) as f64;
        foot * mean
    };
    let (ea, eb) = (extension(t.a), extension(t.b));
    if ea.norm() <= MIN_EXTENSION_MM || eb.norm() <= MIN_EXTENSION_MM {
        return Err(CalibrateError::Quadrant(format!(
            "cannot tell the boards apart: they extend {:.0} mm and {:.0} mm from the corner \
             (at least {MIN_EXTENSION_MM} mm each is needed to infer the quadrant); give the \
             camera's quadrant",
            ea.norm(),
            eb.norm()
        )));
    }
    // x × y = z: the board extending along x comes first.
    let (xz, yz, ext) = if ea.cross(&eb).dot(&up) > 0.0 {
        (t.a, t.b, ea)
    } else {
        (t.b, t.a, eb)
    };
    let n = candidates[yz].plane.normal.into_inner();
    let x = if n.dot(&ext) > 0.0 { n } else { -n };
    Ok((xz, yz, x))
}

/// The paper's sign rule: the camera stands in quadrant `q`, so the field
/// x axis is the yz board's normal turned to the camera's side times the
/// sign of the camera's x, and y the xz board's likewise. Which board is
/// which follows from the frame being right-handed (x × y along the floor
/// normal, which faces the camera): swapping the boards flips x × y, so
/// exactly one way round is right.
fn sign_rule(
    candidates: &[PlaneModel],
    t: &Triple,
    q: Quadrant,
) -> Result<(usize, usize, Vector3<f64>), CalibrateError> {
    let up = t.floor_plane.normal.into_inner();
    let (sx, sy) = q.signs();
    // The camera is the camera frame's origin: its signed distance from a
    // plane n·p + d = 0 through the corner is d = −n·corner.
    let toward_camera = |c: usize| -> Result<Vector3<f64>, CalibrateError> {
        let n = candidates[c].plane.normal.into_inner();
        let distance_mm = -n.dot(&t.corner.coords);
        if distance_mm.abs() < ON_AXIS_MM {
            return Err(CalibrateError::Quadrant(format!(
                "quadrant {} cannot give the axes' signs: the camera stands {:.0} mm from one \
                 board's plane (less than {ON_AXIS_MM} mm), on a field axis and so in no quadrant",
                q.0,
                distance_mm.abs()
            )));
        }
        Ok(n * distance_mm.signum())
    };
    let (na, nb) = (toward_camera(t.a)?, toward_camera(t.b)?);
    if (sx * nb).cross(&(sy * na)).dot(&up) > 0.0 {
        Ok((t.a, t.b, sx * nb))
    } else {
        Ok((t.b, t.a, sx * na))
    }
}

/// A camera closer than this to a board's plane stands on a field axis:
/// which side of the board it is on, and so its quadrant, is lost in the
/// noise of the plane.
const ON_AXIS_MM: f64 = 50.0;

/// The paper's equations 8–10: the x normal (the yz board's) made
/// orthogonal to the floor's, y completing the frame, the origin at
/// `corner` (camera frame, where the three planes meet). Normals must point
/// along the field axes.
pub fn paper_pose(floor: &Plane, yz_board: &Plane, corner: &Point3<f64>) -> CameraPose {
    let n_z = floor.normal.into_inner();
    let n_x = (yz_board.normal.into_inner() - yz_board.normal.dot(&n_z) * n_z).normalize();
    let n_y = n_z.cross(&n_x);
    let camera_from_field = Matrix3::from_columns(&[n_x, n_y, n_z]);
    let rotation = Rotation3::from_matrix_unchecked(camera_from_field.transpose());
    CameraPose {
        field_from_camera: Isometry3::from_parts(
            Translation3::from(-(rotation * corner.coords)),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ),
    }
}

/// Points of the pool assigned to exactly one plane of the pose's field
/// frame, within that plane's band: [floor, xz board, yz board].
fn assign(
    points: &[Point3<f64>],
    pool: &[usize],
    field_from_camera: &Isometry3<f64>,
    bands: [f64; 3],
) -> [Vec<usize>; 3] {
    let mut sets: [Vec<usize>; 3] = Default::default();
    for &i in pool {
        let q = field_from_camera * points[i];
        let r = [q.z.abs(), q.y.abs(), q.x.abs()];
        let within: Vec<usize> = (0..3).filter(|&k| r[k] <= bands[k]).collect();
        if let [k] = within[..] {
            sets[k].push(i);
        }
    }
    sets
}

pub(crate) fn rms_along(
    points: &[Point3<f64>],
    set: &[usize],
    field_from_camera: &Isometry3<f64>,
    axis: usize,
) -> f64 {
    if set.is_empty() {
        return f64::NAN;
    }
    let sum: f64 = set
        .iter()
        .map(|&i| (field_from_camera * points[i])[axis].powi(2))
        .sum();
    (sum / set.len() as f64).sqrt()
}

/// Gauss–Newton on the pose: minimise the squared field z of floor points,
/// y of xz-board points and x of yz-board points together, re-selecting
/// each plane's points in a band of three times its RMS residual.
fn refine(
    points: &[Point3<f64>],
    pool: &[usize],
    pose: &mut Isometry3<f64>,
    threshold: f64,
    min_band: f64,
) -> ([Vec<usize>; 3], usize) {
    let mut bands = [threshold / 2.0; 3];
    let mut iterations = 0;
    const MAX_ITERATIONS: usize = 30;
    let mut sets = assign(points, pool, pose, bands);
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for (k, set) in sets.iter().enumerate() {
            let axis = [2usize, 1, 0][k];
            let e = Vector3::ith(axis, 1.0);
            for &i in set {
                let s = pose.rotation * points[i].coords;
                let r = s[axis] + pose.translation.vector[axis];
                let w = s.cross(&e);
                let j = Vector6::new(w.x, w.y, w.z, e.x, e.y, e.z);
                jtj += j * j.transpose();
                jtr += j * r;
            }
        }
        let Some(delta) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else {
            break;
        };
        let omega = Vector3::new(delta[0], delta[1], delta[2]);
        let dt = Vector3::new(delta[3], delta[4], delta[5]);
        let rot = UnitQuaternion::from_scaled_axis(omega);
        *pose = Isometry3::from_parts(
            Translation3::from(pose.translation.vector + dt),
            rot * pose.rotation,
        );
        for (k, band) in bands.iter_mut().enumerate() {
            let rms = rms_along(points, &sets[k], pose, [2, 1, 0][k]);
            if rms.is_finite() {
                *band = (3.0 * rms).clamp(min_band, threshold);
            }
        }
        let next = assign(points, pool, pose, bands);
        let settled = next == sets && omega.norm() < 1e-10 && dt.norm() < 1e-7;
        sets = next;
        if settled {
            break;
        }
    }
    (sets, iterations)
}

/// Field axes seen from the camera (unit normal of the plane whose field
/// coordinate `axis` is zero).
pub fn field_axis_in_camera(pose: &CameraPose, axis: usize) -> UnitVector3<f64> {
    let r = pose.field_from_camera.rotation.to_rotation_matrix();
    UnitVector3::new_normalize(r.matrix().row(axis).transpose())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The floor and the two boards as documented (xz along +x, yz along
    /// +y), every 20 mm, in the camera frame of a camera at `at` looking at
    /// the origin. Not a depth image: every point is kept, even on a board
    /// the camera sees edge-on, which no sensor returns.
    fn corner_points(at: Point3<f64>) -> Vec<Point3<f64>> {
        let camera_from_field = CameraPose::looking_at(at, Point3::origin())
            .field_from_camera
            .inverse();
        let step = |i: i32| f64::from(i) * 20.0;
        let floor = (-60..=60).flat_map(|i| (-40..=60).map(move |j| (step(i), step(j), 0.0)));
        let xz = (0..=55).flat_map(|i| (1..=30).map(move |k| (step(i), 0.0, step(k))));
        let yz = (0..=50).flat_map(|j| (1..=30).map(move |k| (0.0, step(j), step(k))));
        floor
            .chain(xz)
            .chain(yz)
            .map(|(x, y, z)| camera_from_field * Point3::new(x, y, z))
            .filter(|p| p.z > 0.0)
            .collect()
    }

    fn with_quadrant(q: u8) -> CalibrateOptions {
        CalibrateOptions {
            quadrant: Some(Quadrant::new(q).unwrap()),
            ..CalibrateOptions::default()
        }
    }

    #[test]
    fn a_quadrant_is_refused_for_a_camera_on_a_field_axis() {
        // In the yz board's plane: on the field's y axis.
        let at = Point3::new(0.0, 2500.0, 1000.0);
        let points = corner_points(at);
        let by_layout = solve(&points, &CalibrateOptions::default()).unwrap();
        assert!((by_layout.pose.position_mm() - at).norm() < 1.0);
        for q in 1..=4 {
            let e = solve(&points, &with_quadrant(q)).unwrap_err().to_string();
            assert!(
                e.contains(&format!("quadrant {q} cannot give the axes' signs"))
                    && e.contains("on a field axis"),
                "{e}"
            );
        }
        // A step off the axis and the quadrant applies again.
        let at = Point3::new(-300.0, 2500.0, 1000.0);
        let found = solve(&corner_points(at), &with_quadrant(2)).unwrap();
        assert!((found.pose.position_mm() - at).norm() < 1.0);
    }
}
