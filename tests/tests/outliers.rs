//! The filter stage's outlier rule on the simulated matches, where every
//! pixel's truth is known (`render_labelled`): what it drops is flying
//! pixels and noise, and the robots and balls stay.

use pcs_filter::{Filter, OutlierRule};
use pcs_frame::{DepthFrame, FieldCloud};
use pcs_geometry::{CropBox, DepthRange};
use pcs_sim::{SceneKind, SimConfig, label};

/// Per run: object points the crop keeps, of them kept by the rule, and
/// all points the crop keeps, of them kept by the rule, of the dropped
/// ones mixed pixels.
#[derive(Debug, Default)]
struct Tally {
    objects: u64,
    objects_kept: u64,
    points: u64,
    points_kept: u64,
    dropped_mixed: u64,
}

fn tally(
    config: &SimConfig,
    frames: impl Iterator<Item = u64> + Clone,
    rule: OutlierRule,
) -> Tally {
    let crop = CropBox::default();
    let mut t = Tally::default();
    let everything = OutlierRule {
        radius_mm: 0,
        min_neighbours: 0,
    };
    for camera in 1..=4 {
        let mut sim = pcs_acquire::simulated_camera_with(camera, config).unwrap();
        let intrinsics = sim.intrinsics();
        let deprojector =
            pcs_transform::Deprojector::new(&intrinsics, &sim.pose(), DepthRange::default());
        let mut depth: Box<DepthFrame> = DepthFrame::boxed_zeroed();
        depth.header.width = intrinsics.width as u16;
        depth.header.height = intrinsics.height as u16;
        let mut labels = vec![0u8; intrinsics.pixels()];
        let mut field = FieldCloud::boxed_zeroed();
        let mut out = FieldCloud::boxed_zeroed();
        let (mut all, mut filtered) = (
            Filter::new(crop, Some(everything)),
            Filter::new(crop, Some(rule)),
        );
        for seq in frames.clone() {
            let (d, c) = depth.pixels_mut();
            sim.render_labelled(seq, d, c, &mut labels);
            let (d, c) = depth.pixels();
            deprojector.deproject(d, c, &mut field);
            let width = intrinsics.width as usize;
            all.apply(&field, width, &mut out);
            filtered.apply(&field, width, &mut out);
            let kept: std::collections::HashSet<u32> =
                filtered.kept_pixels().iter().copied().collect();
            for &i in all.kept_pixels() {
                let l = labels[i as usize];
                let object = label::object_index(l).is_some() && l & label::MIXED == 0;
                let in_kept = kept.contains(&i);
                t.points += 1;
                t.points_kept += u64::from(in_kept);
                t.objects += u64::from(object);
                t.objects_kept += u64::from(object && in_kept);
                t.dropped_mixed += u64::from(!in_kept && l & label::MIXED != 0);
            }
        }
    }
    t
}

#[test]
fn the_outlier_rule_keeps_the_robots_and_balls_and_drops_flying_pixels() {
    for (name, config) in [
        ("paper match", SimConfig::DEFAULT),
        (
            "humanoid match",
            SimConfig::new(SceneKind::HumanoidMatch, 1),
        ),
    ] {
        let t = tally(&config, (0..300).step_by(30), OutlierRule::default());
        let objects = t.objects_kept as f64 / t.objects as f64;
        let dropped = t.points - t.points_kept;
        println!(
            "{name}: {} points, {:.1} % dropped ({:.0} % of them mixed pixels); object points kept {:.2} %",
            t.points,
            100.0 * dropped as f64 / t.points as f64,
            100.0 * t.dropped_mixed as f64 / dropped.max(1) as f64,
            100.0 * objects
        );
        assert!(objects >= 0.995, "{name}: {t:?}");
        // It drops something, and mostly what it should.
        assert!(dropped * 50 > t.points, "{name}: {t:?}");
        assert!(t.dropped_mixed * 2 > dropped, "{name}: {t:?}");
    }
}
