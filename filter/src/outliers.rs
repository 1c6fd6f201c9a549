//! Dropping flying pixels and isolated points, using that the transform's
//! cloud is organized: point `i` is pixel `i` of a `width`-wide image, so
//! its neighbours in space are found among its eight neighbours in the
//! image, without a search structure.
//!
//! Why: a time-of-flight camera gives pixels on a depth edge a reading
//! between the two surfaces (mixed or "flying" pixels), which smear into
//! the empty space beside every robot, and noise leaves single points
//! with nothing near them. Both look like objects to a client. A real
//! surface's pixel has neighbours on the same surface a pixel spacing
//! away (14 mm at 5 m for a Kinect v2); a flying pixel's neighbours are on
//! the surfaces it lies between, hundreds of millimetres along the ray
//! from it.
//!
//! Rule: a point is kept when at least [`OutlierRule::min_neighbours`] of
//! its eight image neighbours have a reading within
//! [`OutlierRule::radius_mm`] of it in space. Neighbours need not be kept
//! by the crop themselves: a robot's foot has floor next to it.
//!
//! Cost: only the points the crop kept are tested (a few thousand of the
//! 217,088 pixels), eight integer distances each.
//!
//! What it is not: no background model (static furniture is a surface like
//! any other) and no clustering.

use pcs_frame::FieldCloud;

/// When a point is an outlier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutlierRule {
    /// A neighbour this close (3-D distance) supports a point.
    pub radius_mm: u16,
    /// Supporting neighbours (of eight) a point needs to be kept.
    pub min_neighbours: u8,
}

impl Default for OutlierRule {
    /// 50 mm, 1 neighbour: on the simulated matches it drops 5–6 % of the
    /// points the crop keeps, 96 % of them flying pixels, and keeps 99.8 %
    /// of the robots' and balls' points (`tests/tests/outliers.rs`). A
    /// tighter radius or a second neighbour drops more noise but also the
    /// edges of robots far from the camera, where pixels are 15–20 mm
    /// apart and their depth noise as large.
    fn default() -> OutlierRule {
        OutlierRule {
            radius_mm: 50,
            min_neighbours: 1,
        }
    }
}

/// Keeps, in place and in order, the points `0..cloud.len` of `cloud`
/// whose pixel (`pixels[k]` for point `k`, an index into `organized`, a
/// `width`-wide organized cloud; fastest in increasing order, as the crop
/// leaves them) has enough close neighbours in
/// `organized`; returns how many are kept, and leaves their pixels first
/// in `pixels`.
///
/// # Panics
/// If `pixels` is shorter than `cloud.len`, or `width` is 0.
pub fn drop_outliers(
    organized: &FieldCloud,
    width: usize,
    pixels: &mut [u32],
    cloud: &mut FieldCloud,
    rule: OutlierRule,
) -> usize {
    assert!(width > 0, "an organized cloud has a width");
    let n = cloud.len();
    let pixels = &mut pixels[..n];
    let total = organized.len();
    let height = total / width;
    let r = i32::from(rule.radius_mm);
    // Heights are half millimetres: compare 4·(dx² + dy²) + dz_half² with
    // (2r)², all in whole numbers.
    let limit = 4 * r * r;
    let (xs, ys, zs) = (
        &organized.x_mm[..total],
        &organized.y_mm[..total],
        &organized.z_half_mm[..total],
    );
    let supports = |i: usize, j: usize| -> bool {
        if xs[j] == FieldCloud::MISSING {
            return false;
        }
        let dx = i32::from(xs[i]) - i32::from(xs[j]);
        let dy = i32::from(ys[i]) - i32::from(ys[j]);
        let dz = i32::from(zs[i]) - i32::from(zs[j]);
        // Two far points could overflow i32 only beyond ±23 km.
        dx.abs() <= r && dy.abs() <= r && 4 * (dx * dx + dy * dy) + dz * dz <= limit
    };
    // Row neighbours first: on a surface they are the nearest, so a point
    // is usually decided by the first one or two.
    const AROUND: [(isize, isize); 8] = [
        (-1, 0),
        (1, 0),
        (0, -1),
        (0, 1),
        (-1, -1),
        (1, -1),
        (-1, 1),
        (1, 1),
    ];
    let (w, h) = (width as isize, height as isize);
    // Pixels come in image order (the crop keeps it): the row is followed
    // rather than divided for, a division costing as much as the test.
    let (mut row, mut row_start) = (0usize, 0usize);
    crate::retain(cloud, pixels, |i, _| {
        if rule.min_neighbours == 0 {
            return true;
        }
        if i < row_start {
            (row, row_start) = (i / width, i / width * width);
        }
        while i >= row_start + width {
            row += 1;
            row_start += width;
        }
        let (u, v) = ((i - row_start) as isize, row as isize);
        let mut support = 0u8;
        for (du, dv) in AROUND {
            let (uu, vv) = (u + du, v + dv);
            if uu < 0 || vv < 0 || uu >= w || vv >= h {
                continue;
            }
            support += u8::from(supports(i, (vv * w + uu) as usize));
            if support >= rule.min_neighbours {
                return true;
            }
        }
        false
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `w × h` organized cloud of a flat wall 2 m away (x = 2000 mm),
    /// one pixel per 10 mm.
    fn wall(w: usize, h: usize) -> Box<FieldCloud> {
        let mut c = FieldCloud::boxed_zeroed();
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                c.x_mm[i] = 2000;
                c.y_mm[i] = (u * 10) as i16;
                c.z_half_mm[i] = (2 * v * 10) as i16;
                c.rgb555[i] = i as u16;
            }
        }
        c.len = (w * h) as u32;
        c
    }

    fn all_of(organized: &FieldCloud) -> (Box<FieldCloud>, Vec<u32>) {
        let mut cloud = FieldCloud::boxed_zeroed();
        let n = organized.len();
        cloud.x_mm[..n].copy_from_slice(&organized.x_mm[..n]);
        cloud.y_mm[..n].copy_from_slice(&organized.y_mm[..n]);
        cloud.z_half_mm[..n].copy_from_slice(&organized.z_half_mm[..n]);
        cloud.rgb555[..n].copy_from_slice(&organized.rgb555[..n]);
        cloud.len = n as u32;
        (cloud, (0..n as u32).collect())
    }

    #[test]
    fn a_surface_is_kept_whole_even_at_its_corners() {
        let (w, h) = (12, 9);
        let organized = wall(w, h);
        let (mut cloud, mut pixels) = all_of(&organized);
        let kept = drop_outliers(
            &organized,
            w,
            &mut pixels,
            &mut cloud,
            OutlierRule::default(),
        );
        // A corner pixel has three neighbours, all on the wall.
        assert_eq!(kept, w * h);
        assert_eq!(&cloud.rgb555[..kept], &organized.rgb555[..kept]);
    }

    #[test]
    fn a_flying_pixel_and_a_lone_point_are_dropped() {
        let (w, h) = (12, 9);
        let mut organized = wall(w, h);
        // A flying pixel: half way along the ray towards the camera.
        let flying = 4 * w + 5;
        organized.x_mm[flying] = 1000;
        // A lone point: nothing around it has a reading.
        let lone = 6 * w + 8;
        for v in 5..=7 {
            for u in 7..=9 {
                let i = v * w + u;
                if i != lone {
                    organized.x_mm[i] = FieldCloud::MISSING;
                    organized.y_mm[i] = FieldCloud::MISSING;
                    organized.z_half_mm[i] = FieldCloud::MISSING;
                }
            }
        }
        let (mut cloud, mut pixels) = all_of(&organized);
        // The crop would not keep missing points: neither does this test.
        let readings: Vec<u32> = pixels
            .iter()
            .copied()
            .filter(|&i| organized.x_mm[i as usize] != FieldCloud::MISSING)
            .collect();
        for (k, &i) in readings.iter().enumerate() {
            let i = i as usize;
            cloud.x_mm[k] = organized.x_mm[i];
            cloud.y_mm[k] = organized.y_mm[i];
            cloud.z_half_mm[k] = organized.z_half_mm[i];
            cloud.rgb555[k] = organized.rgb555[i];
        }
        cloud.len = readings.len() as u32;
        pixels = readings;
        let kept = drop_outliers(
            &organized,
            w,
            &mut pixels,
            &mut cloud,
            OutlierRule::default(),
        );
        let kept_pixels: Vec<u16> = cloud.rgb555[..kept].to_vec();
        assert!(!kept_pixels.contains(&(flying as u16)));
        assert!(!kept_pixels.contains(&(lone as u16)));
        // The wall around the flying pixel stays: each of its neighbours
        // still has seven others on the wall.
        assert_eq!(kept, pixels.len() - 2, "{kept_pixels:?}");
    }

    #[test]
    fn the_rule_is_its_radius_and_count() {
        let (w, h) = (3, 3);
        let mut organized = wall(w, h);
        // The centre 25 mm in front of the wall: within 30 mm of its four
        // edge neighbours (10 mm aside), beyond 20 mm of them.
        organized.x_mm[4] = 1975;
        let (mut cloud, mut pixels) = all_of(&organized);
        let rule = |radius_mm, min_neighbours| OutlierRule {
            radius_mm,
            min_neighbours,
        };
        let centre_kept = |r: OutlierRule| {
            let mut c = cloud.clone();
            let kept = drop_outliers(&organized, w, &mut pixels.clone(), &mut c, r);
            c.rgb555[..kept].contains(&4)
        };
        // Edge neighbours at √(25² + 10²) = 26.9 mm, diagonals at
        // √(25² + 10² + 10²) = 28.7 mm.
        assert!(centre_kept(rule(30, 8)));
        assert!(!centre_kept(rule(27, 5)));
        assert!(centre_kept(rule(27, 4)));
        assert!(!centre_kept(rule(20, 1)));
        let kept = drop_outliers(&organized, w, &mut pixels, &mut cloud, rule(20, 1));
        assert_eq!(kept, 8);
    }
}
