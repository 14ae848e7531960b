//! Fusion tests: contours and Algorithm 1's pieces, voxel/outlier filters, PCA, metrics, and
//! ground-truth-first synthetic scenes (box people ray-cast into three RGB-D cameras).

use bodyfuse::cloud::{LabelledPoint, NO_PERSON};
use bodyfuse::cv::contour::{find_label_contours, label_bounds, point_polygon_test};
use bodyfuse::eval::seg::{confusion_of, match_persons, seg_metrics, true_centroids, Confusion};
use bodyfuse::fuse::boxes::{find_nearest_detection, is_lower_limb, iterate_to_center, mean_depth, remove_outliers, PixelDepth};
use bodyfuse::fuse::outlier::statistical_outlier_mask;
use bodyfuse::fuse::person::{part_centroids, pca_ellipsoid};
use bodyfuse::fuse::synthetic::{render, ring_cameras, BoxPerson, ParserFaults, Scene, SyntheticView};
use bodyfuse::fuse::voxel::voxel_downsample;
use bodyfuse::fuse::{fuse_views, FuseConfig, FusionOutput, OverlapRule, PartCentre, ViewInput};
use bodyfuse::geom::{Point3, Vector3};
use bodyfuse::image::{Image, LabelImage};
use bodyfuse::parts::Part;
use proptest::prelude::*;

fn lp(p: [f32; 3], part: u8) -> LabelledPoint {
    LabelledPoint {
        p_world: p,
        rgb: [0, 0, 0],
        part,
        person: NO_PERSON,
        camera: 0,
    }
}

// ---------------------------------------------------------------- contours (OpenCV adapter)

fn rect(img: &mut LabelImage, x0: u32, y0: u32, x1: u32, y1: u32, l: u8) {
    for y in y0..=y1 {
        for x in x0..=x1 {
            img.set(x, y, l);
        }
    }
}

#[test]
fn contours_of_two_squares_have_their_centres_and_areas() {
    let mut img: LabelImage = Image::new(64, 48, 1);
    rect(&mut img, 5, 5, 14, 14, 2);
    rect(&mut img, 30, 20, 49, 39, 2);
    rect(&mut img, 52, 2, 60, 8, 1);
    let b = label_bounds(&img);
    assert_eq!(b[2], Some([5, 5, 49, 39]));
    assert_eq!(b[1], Some([52, 2, 60, 8]));
    assert_eq!(b[3], None);
    let mut cs = find_label_contours(&img, 2, b[2]).unwrap();
    assert_eq!(cs.len(), 2);
    cs.sort_by(|a, b| a.area_px.total_cmp(&b.area_px));
    // Contour polygons run through pixel centres: a 10×10 square has polygon area 9×9.
    assert!((cs[0].area_px - 81.0).abs() < 1e-6, "{}", cs[0].area_px);
    assert!((cs[1].area_px - 361.0).abs() < 1e-6);
    assert!((cs[0].centre_of_mass[0] - 9.5).abs() < 1e-6 && (cs[0].centre_of_mass[1] - 9.5).abs() < 1e-6);
    assert!((cs[1].centre_of_mass[0] - 39.5).abs() < 1e-6 && (cs[1].centre_of_mass[1] - 29.5).abs() < 1e-6);
    // The same with no ROI.
    assert_eq!(find_label_contours(&img, 2, None).unwrap().len(), 2);
    assert!(point_polygon_test(&cs[0], 9.0, 9.0).unwrap() > 0.0);
    assert!(point_polygon_test(&cs[0], 20.0, 9.0).unwrap() < 0.0);
    assert_eq!(point_polygon_test(&cs[0], 5.0, 9.0).unwrap(), 0.0);
    // A region touching the image border is closed too.
    let mut edge: LabelImage = Image::new(16, 16, 1);
    rect(&mut edge, 0, 0, 3, 15, 5);
    let c = find_label_contours(&edge, 5, None).unwrap();
    assert_eq!(c.len(), 1);
    assert!((c[0].area_px - 45.0).abs() < 1e-6);
    // An empty image has none.
    assert!(find_label_contours(&Image::new(8, 8, 1), 1, None).unwrap().is_empty());
}

#[test]
fn centre_outside_a_u_shape_walks_to_the_nearest_inside_pixel() {
    // A "U" (crossed-arms-like): the centre of mass lies in the gap.
    let mut img: LabelImage = Image::new(40, 40, 1);
    rect(&mut img, 5, 5, 10, 34, 3);
    rect(&mut img, 29, 5, 34, 34, 3);
    rect(&mut img, 5, 29, 34, 34, 3);
    let cs = find_label_contours(&img, 3, None).unwrap();
    assert_eq!(cs.len(), 1);
    let c = &cs[0];
    let com = c.centre_of_mass;
    assert!(
        point_polygon_test(c, com[0], com[1]).unwrap() < 0.0,
        "centre {com:?} should be outside"
    );
    let inside = |x: i32, y: i32| x >= 0 && y >= 0 && x < 40 && y < 40 && img.get(x as u32, y as u32) == 3;
    let p = iterate_to_center(c, com, 40, inside).unwrap();
    assert!(inside(p[0] as i32, p[1] as i32));
    // Nearest along an axis: the gap is 18 px wide around x≈20, the bottom bar is below.
    let d = ((p[0] - com[0]).powi(2) + (p[1] - com[1]).powi(2)).sqrt();
    assert!(d <= 10.5, "walked {d} px to {p:?} from {com:?}");
    // Nothing inside on the axes: the nearest contour vertex.
    let never = |_: i32, _: i32| false;
    let v = iterate_to_center(c, com, 3, never).unwrap();
    assert!(c.points.iter().any(|q| q[0] as f64 == v[0] && q[1] as f64 == v[1]));
}

#[test]
fn mean_depth_averages_the_window_and_widens_it_when_empty() {
    let s = [
        PixelDepth {
            u: 10.0,
            v: 10.0,
            z_m: 2.0,
        },
        PixelDepth {
            u: 11.0,
            v: 10.0,
            z_m: 2.2,
        },
        PixelDepth {
            u: 30.0,
            v: 10.0,
            z_m: 5.0,
        },
    ];
    assert!((mean_depth(&s, [10.0, 10.0], 2).unwrap() - 2.1).abs() < 1e-6);
    // The median: two samples on the part, one bled onto the wall behind.
    let bled = [
        PixelDepth {
            u: 10.0,
            v: 10.0,
            z_m: 2.0,
        },
        PixelDepth {
            u: 11.0,
            v: 10.0,
            z_m: 2.02,
        },
        PixelDepth {
            u: 12.0,
            v: 10.0,
            z_m: 6.0,
        },
    ];
    assert!((mean_depth(&bled, [11.0, 10.0], 2).unwrap() - 2.02).abs() < 1e-6);
    // 20 px away: found after widening 2 → 4 → 8 → 16.
    assert!((mean_depth(&s[2..], [14.0, 10.0], 2).unwrap() - 5.0).abs() < 1e-6);
    assert_eq!(mean_depth(&s[2..], [100.0, 10.0], 2), None);
    assert_eq!(mean_depth(&[], [1.0, 1.0], 3), None);
}

#[test]
fn nearest_detection_prefers_the_nearest_centre_of_overlapping_boxes() {
    let d = [[0.0, 0.0, 100.0, 100.0], [60.0, 0.0, 160.0, 100.0]];
    assert_eq!(find_nearest_detection(&d, [20.0, 50.0]), Some(0));
    assert_eq!(find_nearest_detection(&d, [90.0, 50.0]), Some(1)); // in both, nearer to 1's centre
    assert_eq!(find_nearest_detection(&d, [70.0, 50.0]), Some(0)); // in both, nearer to 0's centre
    assert_eq!(find_nearest_detection(&d, [200.0, 50.0]), None);
    assert_eq!(find_nearest_detection(&[], [1.0, 1.0]), None);
}

#[test]
fn part_aware_detection_follows_where_parts_sit_in_a_person_box() {
    use bodyfuse::fuse::boxes::find_detection;
    // A tall person behind (box 0) and a shorter one in front (box 1), overlapping.
    let d = [[100.0, 0.0, 160.0, 200.0], [95.0, 30.0, 165.0, 230.0]];
    // The front person's head sits at the top of box 1, which is 15 % down box 0: nearest centre
    // gives it to box 0 (the centres are 15 px apart vertically), the layout to box 1.
    let head = [130.0, 44.0];
    assert_eq!(find_nearest_detection(&d, head), Some(0));
    assert_eq!(find_detection(&d, head, Part::Head.id(), OverlapRule::PartAware), Some(1));
    assert_eq!(find_detection(&d, head, Part::Head.id(), OverlapRule::NearestBoxCentre), Some(0));
    // The back person's head, at the top of box 0 (outside box 1).
    assert_eq!(find_detection(&d, [130.0, 15.0], Part::Head.id(), OverlapRule::PartAware), Some(0));
    // The back person's feet at the bottom of box 0 (inside box 1 too).
    assert_eq!(
        find_detection(&d, [130.0, 197.0], Part::FootLeft.id(), OverlapRule::PartAware),
        Some(0)
    );
    assert_eq!(
        find_detection(&d, [300.0, 195.0], Part::FootLeft.id(), OverlapRule::PartAware),
        None
    );
}

#[test]
fn outlier_bound_is_relaxed_for_lower_limbs() {
    let cfg = FuseConfig {
        max_part_distance_m: 0.5,
        max_lower_limb_distance_m: 1.0,
        ..Default::default()
    };
    let c = |part: Part, z: f64| PartCentre {
        part: part.id(),
        p_world: Point3::new(0.0, 0.0, z),
        pixel: [0.0; 2],
        detection: 0,
        camera_index: 0,
    };
    // Median z = 0: the lower leg 0.8 m away stays (relaxed bound), the torso 0.8 m away goes.
    let centres = vec![
        c(Part::Torso, 0.0),
        c(Part::Head, 0.0),
        c(Part::Torso, 0.0),
        c(Part::LowerLegLeft, 0.8),
        c(Part::Torso, 0.8),
    ];
    let (kept, removed) = remove_outliers(centres, &cfg);
    assert_eq!((kept.len(), removed), (4, 1));
    assert!(kept.iter().any(|k| k.part == Part::LowerLegLeft.id()));
    // A head 3 m away goes and does not drag the reference: all torsos and the foot stay.
    let centres = vec![
        c(Part::Torso, 0.0),
        c(Part::Torso, 0.0),
        c(Part::Torso, 0.0),
        c(Part::Torso, 0.0),
        c(Part::FootLeft, 0.9),
        c(Part::Head, 3.0),
    ];
    let (kept, removed) = remove_outliers(centres, &cfg);
    assert_eq!(removed, 1);
    assert!(kept.iter().all(|k| k.part != Part::Head.id()));
    assert!(is_lower_limb(Part::HandRight.id()) && !is_lower_limb(Part::UpperArmLeft.id()));
}

// ---------------------------------------------------------------- voxels, outliers, PCA

#[test]
fn voxel_downsample_averages_and_votes_per_voxel() {
    let pts = vec![
        lp([0.001, 0.001, 0.001], 2),
        lp([0.003, 0.001, 0.001], 2),
        lp([0.005, 0.009, 0.001], 1),
        lp([0.015, 0.001, 0.001], 5),
        lp([-0.001, 0.001, 0.001], 3),
    ];
    let d = voxel_downsample(&pts, 0.01);
    assert_eq!(d.points.len(), 3);
    assert_eq!(d.voxel_of_input, vec![0, 0, 0, 1, 2]);
    assert_eq!(d.points[0].part, 2);
    assert!((d.points[0].p_world[0] - 0.003).abs() < 1e-6);
    assert_eq!(d.points[1].part, 5);
    assert_eq!(voxel_downsample(&pts, 0.0).points.len(), 5);
    assert!(voxel_downsample(&[], 0.01).points.is_empty());
}

proptest! {
    #[test]
    fn voxel_outputs_stay_in_their_voxel(raw in proptest::collection::vec((-2.0f32..2.0, -2.0f32..2.0, -2.0f32..2.0), 1..300), size in 0.005f64..0.3) {
        let pts: Vec<LabelledPoint> = raw.iter().map(|&(x, y, z)| lp([x, y, z], 1)).collect();
        let d = voxel_downsample(&pts, size);
        prop_assert_eq!(d.voxel_of_input.len(), pts.len());
        prop_assert!(d.points.len() <= pts.len());
        for (i, &v) in d.voxel_of_input.iter().enumerate() {
            let q = d.points[v as usize].p_world;
            for k in 0..3 {
                // Same voxel: the mean lies within one voxel edge of every member.
                prop_assert!((q[k] - pts[i].p_world[k]).abs() as f64 <= size * (1.0 + 1e-4) + 1e-6);
            }
        }
        // Distinct voxels: no two outputs share a voxel.
        let mut keys: Vec<(i64, i64, i64)> = d.voxel_of_input.iter().enumerate().map(|(i, _)| {
            let p = pts[i].p_world; ((p[0] as f64 / size).floor() as i64, (p[1] as f64 / size).floor() as i64, (p[2] as f64 / size).floor() as i64)
        }).collect();
        keys.sort(); keys.dedup();
        prop_assert_eq!(keys.len(), d.points.len());
    }
}

#[test]
fn statistical_filter_removes_isolated_points_and_keeps_the_surface() {
    let mut pts = Vec::new();
    for i in 0..30 {
        for j in 0..30 {
            pts.push(lp([i as f32 * 0.01, j as f32 * 0.01, 0.0], 2));
        }
    }
    let outliers = [[0.15f32, 0.15, 0.5], [1.0, 1.0, 1.0], [-0.4, 0.1, 0.0]];
    for o in outliers {
        pts.push(lp(o, 2));
    }
    let keep = statistical_outlier_mask(&pts, 8, 2.0, 0.0);
    // Without the floor a clean grid loses its sparser border; with it, none.
    let plain = statistical_outlier_mask(&pts[..900], 8, 2.0, 0.0);
    let floored = statistical_outlier_mask(&pts[..900], 8, 2.0, 0.03);
    assert!(plain.iter().filter(|k| !**k).count() > 0 && floored.iter().all(|k| *k));
    assert!(keep[..900].iter().all(|k| *k), "surface points removed");
    assert!(keep[900..].iter().all(|k| !*k), "outliers kept");
    assert!(statistical_outlier_mask(&pts[..5], 8, 2.0, 0.0).iter().all(|k| *k));
}

#[test]
fn grid_filter_agrees_with_the_kd_tree_filter_on_a_voxelised_surface_with_outliers() {
    use bodyfuse::fuse::outlier::grid_outlier_mask;
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    // A noisy cylinder (a limb) of radius 8 cm, voxelised at 1 cm, plus 20 flying points.
    let mut raw = Vec::new();
    for _ in 0..20000 {
        let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
        let z: f32 = rng.random_range(0.0..0.6);
        let r = 0.08 + rng.random_range(-0.002..0.002);
        raw.push(lp([r * a.cos(), r * a.sin(), z], 5));
    }
    let surface = voxel_downsample(&raw, 0.01).points;
    let mut pts = surface.clone();
    for _ in 0..20 {
        pts.push(lp(
            [rng.random_range(0.15..0.5), rng.random_range(-0.3..0.3), rng.random_range(0.0..0.6)],
            5,
        ));
    }
    let grid = grid_outlier_mask(&pts, 0.01, 8, 2.0, 0.03);
    let tree = statistical_outlier_mask(&pts, 8, 2.0, 0.03);
    let n = surface.len();
    assert!(grid[n..].iter().all(|k| !*k) && tree[n..].iter().all(|k| !*k), "flying points kept");
    let lost_grid = grid[..n].iter().filter(|k| !**k).count();
    let lost_tree = tree[..n].iter().filter(|k| !**k).count();
    assert!(
        lost_grid * 100 <= n && lost_tree * 100 <= n,
        "surface lost: grid {lost_grid}, tree {lost_tree} of {n}"
    );
}

#[test]
fn pca_ellipsoid_of_a_box_is_aligned_with_it() {
    // A uniform grid in a 0.4 × 0.2 × 0.1 box centred at (1, 2, 3).
    let mut pts = Vec::new();
    for i in 0..40 {
        for j in 0..20 {
            for k in 0..10 {
                pts.push(Point3::new(
                    1.0 + (i as f64 + 0.5) / 100.0 - 0.2,
                    2.0 + (j as f64 + 0.5) / 100.0 - 0.1,
                    3.0 + (k as f64 + 0.5) / 100.0 - 0.05,
                ));
            }
        }
    }
    let e = pca_ellipsoid(2, pts.iter().copied(), 2.0).unwrap();
    assert!((e.centre - Point3::new(1.0, 2.0, 3.0)).norm() < 1e-9);
    for (axis, (half, dir)) in [(0.2, Vector3::x()), (0.1, Vector3::y()), (0.05, Vector3::z())].iter().enumerate() {
        assert!(e.axes[axis].dot(dir).abs() > 0.999, "axis {axis}: {:?}", e.axes[axis]);
        // σ of a uniform on [-h, h] is h/√3 (the grid's is a hair less).
        let want = 2.0 * half / 3f64.sqrt();
        assert!(
            (e.semi_axes_m[axis] - want).abs() < 0.01 * want + 1e-3,
            "axis {axis}: {} vs {want}",
            e.semi_axes_m[axis]
        );
    }
    assert!(pca_ellipsoid(1, pts[..2].iter().copied(), 2.0).is_none());
    let c = part_centroids(
        &[
            lp([0.0, 0.0, 0.0], 1),
            lp([2.0, 0.0, 0.0], 1),
            lp([5.0, 5.0, 5.0], 0),
            lp([1.0, 1.0, 1.0], 3),
        ],
        2,
    );
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].p_world, Point3::new(1.0, 0.0, 0.0));
}

#[test]
fn depth_pieces_cut_at_depth_jumps_and_between_parts_one_body_does_not_join() {
    // A depth image of four labelled strips side by side: a torso at 2.0 m in front of a torso
    // at 2.5 m (a column of flying pixels between them, at depths in between), an upper leg and
    // then a foot continuing the far torso at 2.5 m.
    use bodyfuse::fuse::pieces::{depth_pieces, NO_PIECE};
    use bodyfuse::fuse::synthetic::look_at_camera;
    let cam = look_at_camera("c", Point3::new(0.0, -3.0, 1.0), Point3::new(0.0, 0.0, 1.0), 100, 40);
    let mut pts: Vec<LabelledPoint> = Vec::new();
    let mut strip = Vec::new();
    let mut seed = 12345u64;
    for y in 5..35u32 {
        for x in 5..85u32 {
            let (z, part, s) = match x {
                5..=24 => (2.0, Part::Torso, 0),
                25 => {
                    seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (2.0 + 0.5 * ((seed >> 33) as f64 / (1u64 << 31) as f64), Part::Torso, 4)
                }
                26..=45 => (2.5, Part::Torso, 1),
                46..=65 => (2.5 + 0.002 * (x - 46) as f64, Part::UpperLegLeft, 2),
                _ => (2.54, Part::FootLeft, 3),
            };
            let p = cam.world_from_depth() * cam.depth.unproject(&bodyfuse::geom::Point2::new(x as f64, y as f64), z);
            pts.push(lp([p.x as f32, p.y as f32, p.z as f32], part as u8));
            strip.push(s);
        }
    }
    let body: Vec<u32> = (0..pts.len() as u32).collect();
    let pieces = depth_pieces(&cam, &pts, &body);
    assert!(pieces.iter().all(|&p| p != NO_PIECE));
    let of = |s: usize| -> Vec<u32> {
        let mut v: Vec<u32> = pieces.iter().zip(&strip).filter(|(_, &t)| t == s).map(|(&p, _)| p).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let (near, far, leg, foot) = (of(0), of(1), of(2), of(3));
    assert_eq!(near.len(), 1, "one surface is one piece: {near:?}");
    assert_eq!(far.len(), 1, "{far:?}");
    assert_ne!(
        near, far,
        "a 0.5 m jump in depth cuts the pieces (flying pixels between them included)"
    );
    assert_eq!(leg, far, "an upper leg joins the torso it touches at the same depth");
    assert_eq!(foot.len(), 1);
    assert_ne!(foot, leg, "a foot touching an upper leg is not one body's surface");
}

// ---------------------------------------------------------------- metrics

#[test]
fn metrics_match_hand_computed_values() {
    // truth:  0 0 0 0 1 1 2 2 ; pred: 0 0 0 1 1 1 2 0
    let truth = [0u8, 0, 0, 0, 1, 1, 2, 2];
    let pred = [0u8, 0, 0, 1, 1, 1, 2, 0];
    let c = confusion_of(pred.iter().copied(), truth.iter().copied());
    let m = seg_metrics(&c);
    // IoU: bg 3/(4+4-3)=60 %, head 2/(2+3-2)=66.7 %, torso 1/(2+1-1)=50 %.
    assert!((m.per_class_iou["background"] - 60.0).abs() < 1e-9);
    assert!((m.per_class_iou["head"] - 200.0 / 3.0).abs() < 1e-9);
    assert!((m.per_class_iou["torso"] - 50.0).abs() < 1e-9);
    assert_eq!(m.per_class_iou.len(), 3);
    assert!((m.miou - (60.0 + 200.0 / 3.0 + 50.0) / 3.0).abs() < 1e-9);
    assert!((m.global_accuracy - 75.0).abs() < 1e-9);
    // Precision: bg 3/4, head 2/3, torso 1/1; recall: 3/4, 1, 1/2.
    assert!((m.average_precision - 100.0 * (0.75 + 2.0 / 3.0 + 1.0) / 3.0).abs() < 1e-9);
    let f1 = |p: f64, r: f64| 2.0 * p * r / (p + r);
    assert!((m.f1 - 100.0 * (f1(0.75, 0.75) + f1(2.0 / 3.0, 1.0) + f1(1.0, 0.5)) / 3.0).abs() < 1e-9);
    // Binary: body = {1,2}: truth body 4 (idx 4..8), pred body 4 (3,4,5,6); TP 3 → 3/5.
    assert!((m.body_iou - 60.0).abs() < 1e-9);
    assert!((m.background_iou - 60.0).abs() < 1e-9);
    assert!((m.binary.global_accuracy - 75.0).abs() < 1e-9);
    // Pascal: head/torso are their own classes.
    assert!((m.pascal.per_class_iou["torso"] - 50.0).abs() < 1e-9);
    // Left and right upper arms fold into one Pascal class.
    let c2 = confusion_of([3u8, 4].into_iter(), [4u8, 3].into_iter());
    let m2 = seg_metrics(&c2);
    assert_eq!(m2.per_class_iou["upper_arm_left"], 0.0);
    assert_eq!(m2.pascal.per_class_iou["upper_arms"], 100.0);
    assert_eq!(m2.side_swapped_percent, 100.0);
    // Side swaps: of the limb points labelled as their part on either side (4 here: three right,
    // one swapped), the swapped share; a point given another part or background does not count.
    let truth = [3u8, 3, 11, 12, 12, 5];
    let pred = [3u8, 4, 11, 12, 0, 7];
    let m3 = seg_metrics(&confusion_of(pred.into_iter(), truth.into_iter()));
    assert!((m3.side_swapped_percent - 25.0).abs() < 1e-9);
    assert_eq!(m.side_swapped_percent, 0.0);
    assert_eq!(seg_metrics(&Confusion::new(15)).miou, 0.0);
}

// ---------------------------------------------------------------- synthetic scenes

const W: u32 = 320;
const H: u32 = 240;

struct Fused {
    views: Vec<SyntheticView>,
    out: FusionOutput,
    dets: Vec<Vec<[f32; 4]>>,
}

fn render_scene(scene: &Scene, faults: &ParserFaults) -> Vec<SyntheticView> {
    ring_cameras(3, 3.5, W, H)
        .iter()
        .enumerate()
        .map(|(i, c)| render(scene, c, i as u8, faults))
        .collect()
}

fn fuse(views: Vec<SyntheticView>, cfg: &FuseConfig) -> Fused {
    let dets: Vec<Vec<[f32; 4]>> = views.iter().map(|v| v.detection_boxes()).collect();
    let out = {
        let inputs: Vec<ViewInput> = views
            .iter()
            .zip(&dets)
            .map(|(v, d)| ViewInput {
                camera_index: v.points.first().map(|p| p.camera).unwrap_or(0),
                camera: &v.camera,
                labels: Some(&v.labels),
                detections: d,
                points: &v.points,
                soft: &[],
            })
            .collect();
        fuse_views(&inputs, cfg).unwrap()
    };
    Fused { views, out, dets }
}

impl Fused {
    fn inputs(&self) -> Vec<ViewInput<'_>> {
        bodyfuse::fuse::synthetic::view_inputs(&self.views, &self.dets)
    }
    fn truth(&self) -> Vec<(u8, u16)> {
        self.views.iter().flat_map(|v| v.truth.iter().copied()).collect()
    }
    /// (with MVR, without MVR) Body IoU.
    fn body_ious(&self) -> (f64, f64) {
        let cloud = self.out.labelled_cloud(&self.inputs());
        let truth = self.truth();
        let with = seg_metrics(&confusion_of(cloud.points.iter().map(|p| p.part), truth.iter().map(|t| t.0)));
        let raw: Vec<u8> = self.views.iter().flat_map(|v| v.points.iter().map(|p| p.part)).collect();
        let without = seg_metrics(&confusion_of(raw.into_iter(), truth.iter().map(|t| t.0)));
        (with.body_iou, without.body_iou)
    }
    /// Fraction of truly-body points given to the right person (after matching persons).
    fn person_accuracy(&self) -> f64 {
        let cloud = self.out.labelled_cloud(&self.inputs());
        let truth = self.truth();
        let pts: Vec<[f32; 3]> = cloud.points.iter().map(|p| p.p_world).collect();
        let tc = true_centroids(&pts, &truth, 1);
        let found: Vec<Point3> = self.out.persons.iter().map(|p| p.centroid).collect();
        let m = match_persons(&found, &tc, 0.5);
        let (mut ok, mut n) = (0usize, 0usize);
        for (p, t) in cloud.points.iter().zip(&truth) {
            if t.1 == NO_PERSON {
                continue;
            }
            n += 1;
            if m.iter().any(|&(f, k)| k == t.1 && p.person == f as u16) {
                ok += 1;
            }
        }
        ok as f64 / n.max(1) as f64
    }
}

fn one_person() -> Scene {
    Scene {
        persons: vec![BoxPerson::standing(0.1, -0.2, 0.4, 1.75)],
        clutter: vec![],
        room_half_m: 5.0,
    }
}

#[test]
fn perfect_labels_give_one_person_and_true_centroids() {
    let f = fuse(render_scene(&one_person(), &ParserFaults::default()), &FuseConfig::default());
    assert_eq!(f.out.persons.len(), 1, "notes: {:?}", f.out.notes);
    assert_eq!(f.out.view_boxes.iter().filter(|v| !v.boxes.is_empty()).count(), 3);
    let (with, without) = f.body_ious();
    eprintln!("perfect labels: {:?}; body IoU {with:.2} (MVR) vs {without:.2}", f.out.stats);
    assert!(without > 99.99, "perfect labels without MVR: {without}");
    assert!(with >= 98.0, "MVR must not lose body points with perfect labels: {with}");
    // Part centroids of the output vs the true (visible-surface) centroids.
    let cloud = f.out.labelled_cloud(&f.inputs());
    let pts: Vec<[f32; 3]> = cloud.points.iter().map(|p| p.p_world).collect();
    let tc = true_centroids(&pts, &f.truth(), 10);
    let t = &tc[&0];
    let p = &f.out.persons[0];
    assert!(
        (p.centroid - t.body).norm() < 0.03,
        "body centroid off by {}",
        (p.centroid - t.body).norm()
    );
    for c in &p.centroids {
        let e = (c.p_world - t.parts[&c.part]).norm();
        assert!(e < 0.03, "part {} centroid off by {e}", c.part);
    }
    assert!(p.centroids.len() >= 12, "only {} part centroids", p.centroids.len());
    // Ellipsoids: the torso's longest axis is vertical.
    let torso = p.ellipsoids.iter().find(|e| e.part == Part::Torso.id()).unwrap();
    assert!(torso.axes[0].z.abs() > 0.95, "{:?}", torso.axes[0]);
    // Every output point lies in the person's box (grown by the margin).
    assert!(p.cloud.points.iter().all(|q| p.bbox.contains(&q.p_world, 0.3 + 1e-6)));
}

#[test]
fn mvr_removes_bled_labels_and_objects_taken_for_body_parts() {
    let scene = Scene {
        persons: vec![BoxPerson::standing(0.0, 0.0, 1.0, 1.75)],
        clutter: vec![bodyfuse::fuse::synthetic::Block {
            centre: Point3::new(-1.2, 1.2, 0.5),
            half: Vector3::new(0.3, 0.3, 0.5),
            yaw: 0.3,
        }],
        room_half_m: 4.0,
    };
    let faults = ParserFaults {
        bleed_px: 3,
        clutter_as: Some(Part::Torso),
        depth_noise_m: 0.005,
        seed: 3,
    };
    let f = fuse(render_scene(&scene, &faults), &FuseConfig::default());
    assert_eq!(f.out.persons.len(), 1, "{:?}", f.out.boxes);
    let (with, without) = f.body_ious();
    eprintln!("bleed + clutter: {:?}; body IoU {with:.2} (MVR) vs {without:.2}", f.out.stats);
    assert!(with > without + 10.0, "MVR body IoU {with} vs {without} without");
    assert!(f.out.stats.outside_boxes > 0);
    // Paper's rule variant gives the same persons here.
    let f2 = fuse(
        f.views.clone(),
        &FuseConfig {
            overlap: OverlapRule::NearestBoxCentre,
            ..Default::default()
        },
    );
    assert_eq!(f2.out.persons.len(), 1);
}

#[test]
fn people_close_together_are_separated() {
    // Two people 0.45 m apart facing each other (their boxes overlap), and a third apart.
    let scene = Scene {
        persons: vec![
            BoxPerson::standing(-0.22, 0.0, 0.0, 1.8),
            BoxPerson::standing(0.23, 0.05, std::f64::consts::PI, 1.65),
            BoxPerson::standing(1.2, -1.2, 2.0, 1.7),
        ],
        clutter: vec![],
        room_half_m: 5.0,
    };
    let views = render_scene(
        &scene,
        &ParserFaults {
            depth_noise_m: 0.003,
            ..Default::default()
        },
    );
    let by_part = fuse(views.clone(), &FuseConfig::default());
    let by_box = fuse(
        views,
        &FuseConfig {
            overlap: OverlapRule::NearestBoxCentre,
            ..Default::default()
        },
    );
    for vb in &by_part.out.view_boxes {
        for b in &vb.boxes {
            eprintln!(
                "view {} box mean {:?} centres {:?}",
                vb.camera_index,
                b.p_mean,
                b.centres
                    .iter()
                    .map(|c| (c.part, c.detection, [c.p_world.x as f32, c.p_world.y as f32, c.p_world.z as f32]))
                    .collect::<Vec<_>>()
            );
        }
    }
    for b in &by_part.out.boxes {
        eprintln!(
            "merged box mean {:?} min {:?} max {:?} cams {:?}",
            b.p_mean, b.p_min, b.p_max, b.cameras
        );
    }
    assert_eq!(by_part.out.persons.len(), 3, "{:?}", by_part.out.notes);
    assert!(by_part.out.stats.ambiguous > 0, "the test needs overlapping boxes");
    let (a_part, a_box) = (by_part.person_accuracy(), by_box.person_accuracy());
    eprintln!("person assignment accuracy: nearest part centroid {a_part:.4}, nearest box centre {a_box:.4}");
    assert!(a_part >= 0.95, "{a_part}");
    assert!(a_part >= a_box, "part-centroid rule {a_part} worse than box-centre rule {a_box}");
}

// ---------------------------------------------------------------- robustness

#[test]
fn nobody_in_view_gives_an_empty_result_with_notes() {
    let scene = Scene {
        persons: vec![],
        clutter: vec![],
        room_half_m: 4.0,
    };
    let f = fuse(render_scene(&scene, &ParserFaults::default()), &FuseConfig::default());
    assert!(f.out.persons.is_empty() && f.out.boxes.is_empty());
    assert_eq!(f.out.notes.len(), 3);
    assert!(f.out.notes.iter().all(|n| n.message.contains("nobody")), "{:?}", f.out.notes);
    assert_eq!(f.out.labelled_cloud(&f.inputs()).points.iter().filter(|p| p.part != 0).count(), 0);
}

#[test]
fn a_person_seen_by_one_camera_only_is_found() {
    let scene = one_person();
    let mut views = render_scene(&scene, &ParserFaults::default());
    // Cameras 1 and 2 see nothing (labels wiped, detector empty): only camera 0 sees the person.
    for v in views.iter_mut().skip(1) {
        v.labels.data.iter_mut().for_each(|l| *l = 0);
        v.points.iter_mut().for_each(|p| p.part = 0);
        v.detections.iter_mut().for_each(|d| *d = None);
    }
    let f = fuse(views, &FuseConfig::default());
    assert_eq!(f.out.persons.len(), 1);
    assert_eq!(f.out.persons[0].bbox.cameras, vec![0]);
    assert!(f.out.notes.iter().filter(|n| n.camera_index != 0).count() >= 2);
    assert!(f.out.persons[0].num_points_full > 500);
}

#[test]
fn a_camera_without_depth_or_labels_is_noted_and_the_others_go_on() {
    let views = render_scene(&one_person(), &ParserFaults::default());
    let dets: Vec<Vec<[f32; 4]>> = views.iter().map(|v| v.detection_boxes()).collect();
    let none: Vec<LabelledPoint> = Vec::new();
    let inputs = vec![
        ViewInput {
            camera_index: 0,
            camera: &views[0].camera,
            labels: Some(&views[0].labels),
            detections: &dets[0],
            points: &none,
            soft: &[],
        },
        ViewInput {
            camera_index: 1,
            camera: &views[1].camera,
            labels: None,
            detections: &dets[1],
            points: &views[1].points,
            soft: &[],
        },
        ViewInput {
            camera_index: 2,
            camera: &views[2].camera,
            labels: Some(&views[2].labels),
            detections: &dets[2],
            points: &views[2].points,
            soft: &[],
        },
    ];
    let out = fuse_views(&inputs, &FuseConfig::default()).unwrap();
    assert_eq!(out.persons.len(), 1);
    assert!(
        out.notes.iter().any(|n| n.camera_index == 0 && n.message.contains("no depth")),
        "{:?}",
        out.notes
    );
    assert!(out
        .notes
        .iter()
        .any(|n| n.camera_index == 1 && n.message.contains("no part labels")));
    // Camera 1's body points are still labelled through camera 2's box.
    assert!(out.assignments.iter().any(|a| a.view == 1 && a.person == 0));
    // No views at all.
    let empty = fuse_views(&[], &FuseConfig::default()).unwrap();
    assert!(empty.persons.is_empty() && empty.assignments.is_empty());
}

#[test]
fn a_detector_that_finds_nothing_leaves_no_person_and_says_so() {
    let views = render_scene(&one_person(), &ParserFaults::default());
    let inputs: Vec<ViewInput> = views
        .iter()
        .enumerate()
        .map(|(i, v)| ViewInput {
            camera_index: i as u8,
            camera: &v.camera,
            labels: Some(&v.labels),
            detections: &[],
            points: &v.points,
            soft: &[],
        })
        .collect();
    let out = fuse_views(&inputs, &FuseConfig::default()).unwrap();
    assert!(out.persons.is_empty());
    assert!(out.notes.iter().filter(|n| n.message.contains("detector found no person")).count() == 3);
    assert!(out.notes.iter().any(|n| n.message.contains("no person box in any view")));
    assert!(out
        .labelled_cloud(&inputs)
        .points
        .iter()
        .all(|p| p.part == 0 && p.person == NO_PERSON));
    // Without MVR the labels stay as parsed.
    let raw = fuse_views(
        &inputs,
        &FuseConfig {
            mvr: false,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(raw.labelled_cloud(&inputs).points.iter().any(|p| p.part != 0));
}

#[test]
fn config_is_validated_and_rejects_unknown_fields() {
    assert!(FuseConfig::default().validate().is_ok());
    let bad = FuseConfig {
        max_lower_limb_distance_m: 0.1,
        ..Default::default()
    };
    assert!(bad.validate().unwrap_err().to_string().contains("max_lower_limb_distance_m"));
    assert!(FuseConfig {
        voxel_size_m: f64::NAN,
        ..Default::default()
    }
    .validate()
    .is_err());
    let y = "mvr: true\nvoxel_size_m: 0.02\noutlier:\n  k: 12\n";
    let c: FuseConfig = serde_norway::from_str(y).unwrap();
    // Unset fields keep their defaults (the filter is off by default).
    assert_eq!((c.voxel_size_m, c.outlier.k, c.outlier.enabled), (0.02, 12, false));
    assert!(serde_norway::from_str::<FuseConfig>("voxel_size: 0.02\n").is_err());
}

// ---------------------------------------------------------------- the frame job on a recording on disk

mod pipeline {
    use super::*;
    use bodyfuse::calib::Rig;
    use bodyfuse::cv::{write_depth, write_labels, write_rgb};
    use bodyfuse::image::RgbImage;
    use bodyfuse::parse::{boxes_from_instances, InstanceBoxDetector, MaskParser};
    use bodyfuse::pipeline::{Pipeline, PipelineConfig, RecordingSource, TruthInputs};
    use bodyfuse::recording::Recording;
    use std::path::Path;

    /// Writes a one-frame recording of `scene` (3 cameras, masks = the simulated parser output).
    fn write_recording(dir: &Path, scene: &Scene, faults: &ParserFaults) -> Vec<SyntheticView> {
        let views = render_scene(scene, faults);
        let rig = Rig {
            world_frame: None,
            world_up: [0.0, 0.0, 1.0],
            cameras: views.iter().map(|v| v.camera.clone()).collect(),
        };
        rig.save(&dir.join("rig.yaml")).unwrap();
        for v in &views {
            let c = dir.join(&v.camera.id);
            for sub in ["color", "depth", "masks"] {
                std::fs::create_dir_all(c.join(sub)).unwrap();
            }
            let grey: RgbImage = Image::filled(W, H, 3, 128);
            write_rgb(&c.join("color/000000.png"), &grey).unwrap();
            write_depth(&c.join("depth/000000.png"), &v.depth).unwrap();
            write_labels(&c.join("masks/000000.png"), &v.labels).unwrap();
            let g = dir.join("ground_truth").join(&v.camera.id);
            for (sub, img) in [
                ("parts", &v.gt_parts),
                ("instances", &v.gt_instances),
                ("depth_parts", &v.gt_parts),
                ("depth_instances", &v.gt_instances),
            ] {
                std::fs::create_dir_all(g.join(sub)).unwrap();
                write_labels(&g.join(sub).join("000000.png"), img).unwrap();
            }
        }
        views
    }

    #[test]
    fn frame_job_fuses_a_recording_and_reports_a_camera_without_depth() {
        let dir = tempfile::tempdir().unwrap();
        let scene = Scene {
            persons: vec![BoxPerson::standing(0.0, 0.0, 0.5, 1.75)],
            clutter: vec![],
            room_half_m: 4.0,
        };
        write_recording(
            dir.path(),
            &scene,
            &ParserFaults {
                bleed_px: 2,
                ..Default::default()
            },
        );
        let rec = Recording::open(dir.path()).unwrap();
        let parser = MaskParser::new();
        let detector = InstanceBoxDetector;
        let truth = TruthInputs {
            part_masks: true,
            instances: true,
        };
        let source = RecordingSource::new(&rec, truth);
        // A fresh pipeline per call (no tracks carried over: each call is frame 0 again).
        let step = || {
            let mut p = Pipeline::new(rec.rig(), &parser, &detector, PipelineConfig::default(), None).unwrap();
            p.step(source.frame(0).unwrap()).unwrap()
        };
        let r = step();
        assert_eq!(r.report.persons, 1, "{:#?}", r.report);
        assert!(
            r.report
                .cameras
                .iter()
                .all(|c| c.points > 1000 && c.detections == 1 && c.boxes == 1),
            "{:#?}",
            r.report.cameras
        );
        let cloud = &r.cloud;
        assert_eq!(cloud.len(), r.raw_cloud().len());
        assert!(cloud.points.iter().any(|p| p.person == 0));
        // The scene cloud: background down-sampled, the person's points kept.
        let scene_cloud = r.scene_cloud(0.05);
        assert!(scene_cloud.len() < cloud.len());
        assert_eq!(
            scene_cloud.points.iter().filter(|p| p.person == 0).count(),
            r.fusion.persons[0].cloud.len()
        );
        // Remove camera 1's depth: reported, the others go on.
        std::fs::remove_file(dir.path().join("cam1/depth/000000.png")).unwrap();
        let r = step();
        assert_eq!(r.report.persons, 1);
        let c1 = &r.report.cameras[1];
        assert_eq!(c1.points, 0);
        assert!(c1.notes.iter().any(|n| n.contains("depth")), "{:?}", c1.notes);
        // Remove camera 2's masks and ground truth: no labels, a note, still one person.
        std::fs::remove_file(dir.path().join("cam2/masks/000000.png")).unwrap();
        std::fs::remove_file(dir.path().join("ground_truth/cam2/parts/000000.png")).unwrap();
        let r = step();
        assert_eq!(r.report.persons, 1);
        assert!(
            r.report.cameras[2]
                .notes
                .iter()
                .any(|n| n.contains("labels") || n.contains("masks")),
            "{:?}",
            r.report.cameras[2].notes
        );
    }

    #[test]
    fn boxes_from_instances_bound_each_person() {
        let mut m: LabelImage = Image::new(20, 10, 1);
        rect(&mut m, 2, 3, 5, 8, 1);
        rect(&mut m, 10, 0, 12, 2, 3);
        let b = boxes_from_instances(&m);
        assert_eq!(b.len(), 2);
        assert_eq!(b[0].box_px, [2.0, 3.0, 6.0, 9.0]);
        assert_eq!(b[1].box_px, [10.0, 0.0, 13.0, 3.0]);
    }

    #[test]
    fn example_config_parses_and_bad_configs_are_refused() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/run.yaml")).unwrap();
        let cfg = PipelineConfig::from_yaml_str(&text).unwrap();
        assert_eq!(cfg, PipelineConfig::default(), "examples/run.yaml documents the defaults");
        assert!(PipelineConfig::from_yaml_str("fusion:\n  voxel_size_m: -1\n")
            .unwrap_err()
            .to_string()
            .contains("voxel_size_m"));
        assert!(PipelineConfig::from_yaml_str("depth_limits:\n  min_depth_m: 3.0\n  max_depth_m: 1.0\n").is_err());
        assert!(PipelineConfig::from_yaml_str("fusoin: {}\n").is_err());
        assert!(PipelineConfig::from_yaml_str("fusion:\n  soft: {cell_m: 0}\n")
            .unwrap_err()
            .to_string()
            .contains("soft.cell_m"));
        assert!(PipelineConfig::from_yaml_str("fusion:\n  labels: argmax\n").is_err());
        let soft = PipelineConfig::from_yaml_str("fusion:\n  labels: soft\n").unwrap();
        assert_eq!(soft.fusion.labels, bodyfuse::fuse::LabelFusion::Soft);
    }
}

// ---------------------------------------------------------------- multi-view label completion, person core

/// The 2D box (colour pixels, clipped to the image) of a block's corners seen by a camera.
fn block_box(v: &SyntheticView, b: &bodyfuse::fuse::synthetic::Block) -> Option<[f32; 4]> {
    let cam_from_world = v.camera.color_from_world();
    let (s, c) = b.yaw.sin_cos();
    let mut bb = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
    for k in 0..8 {
        let l = Vector3::new(
            if k & 1 == 0 { -b.half.x } else { b.half.x },
            if k & 2 == 0 { -b.half.y } else { b.half.y },
            if k & 4 == 0 { -b.half.z } else { b.half.z },
        );
        let p = b.centre + Vector3::new(c * l.x - s * l.y, s * l.x + c * l.y, l.z);
        let uv = v.camera.color.project_unchecked(&(cam_from_world * p)).ok()?;
        bb = [
            bb[0].min(uv.x as f32),
            bb[1].min(uv.y as f32),
            bb[2].max(uv.x as f32),
            bb[3].max(uv.y as f32),
        ];
    }
    let (w, h) = (v.camera.color.width as f32 - 1.0, v.camera.color.height as f32 - 1.0);
    let bb = [bb[0].max(0.0), bb[1].max(0.0), bb[2].min(w), bb[3].min(h)];
    (bb[0] < bb[2] && bb[1] < bb[3]).then_some(bb)
}

#[test]
fn an_object_taken_for_limbs_and_detected_as_a_person_is_not_a_person() {
    // A box the parser labels "lower arm" and the detector takes for a person in every view.
    let clutter = bodyfuse::fuse::synthetic::Block {
        centre: Point3::new(-1.1, 1.1, 0.45),
        half: Vector3::new(0.25, 0.2, 0.45),
        yaw: 0.4,
    };
    let scene = Scene {
        persons: vec![BoxPerson::standing(0.2, -0.2, 0.3, 1.75)],
        clutter: vec![clutter.clone()],
        room_half_m: 4.5,
    };
    let faults = ParserFaults {
        clutter_as: Some(Part::LowerArmLeft),
        depth_noise_m: 0.003,
        seed: 9,
        ..Default::default()
    };
    let views = render_scene(&scene, &faults);
    let dets: Vec<Vec<[f32; 4]>> = views
        .iter()
        .map(|v| {
            let mut d = v.detection_boxes();
            d.extend(block_box(v, &clutter));
            d
        })
        .collect();
    assert!(
        dets.iter().filter(|d| d.len() == 2).count() >= 2,
        "the object must be detected in ≥ 2 views: {dets:?}"
    );
    let run = |cfg: &FuseConfig| {
        let inputs: Vec<ViewInput> = bodyfuse::fuse::synthetic::view_inputs(&views, &dets);
        let out = fuse_views(&inputs, cfg).unwrap();
        let cloud = out.labelled_cloud(&inputs);
        let truth: Vec<u8> = views.iter().flat_map(|v| v.truth.iter().map(|t| t.0)).collect();
        let iou = seg_metrics(&confusion_of(cloud.points.iter().map(|p| p.part), truth.into_iter())).body_iou;
        (out, iou)
    };
    let (out, iou) = run(&FuseConfig::default());
    let (loose, loose_iou) = run(&FuseConfig {
        min_core_points: 0,
        ..Default::default()
    });
    eprintln!(
        "object as limbs: {} person(s) (without the core test {}), body IoU {iou:.2} vs {loose_iou:.2}; {:?}",
        out.persons.len(),
        loose.persons.len(),
        out.stats
    );
    assert!(
        loose.persons.len() >= 2,
        "without the core test the object is a person (or several)"
    );
    assert_eq!(out.persons.len(), 1, "the object has no head or torso: not a person");
    assert!(out.stats.dropped_persons >= 1);
    assert!(iou > loose_iou + 1.0, "its points are background again: {iou} vs {loose_iou}");
    // The person that is left is the real one.
    assert!((out.persons[0].centroid.coords.xy() - nalgebra::Vector2::new(0.2, -0.2)).norm() < 0.15);
}

#[test]
fn points_a_colour_camera_did_not_see_take_the_label_another_view_gave_them() {
    // Camera 0's colour sensor misses the left half of its depth image (as the narrower colour
    // field of view of a Kinect does): those points come with no colour and no label.
    let mut views = render_scene(&one_person(), &ParserFaults::default());
    {
        let v = &mut views[0];
        let w = v.camera.depth.width;
        for (p, &px) in v.points.iter_mut().zip(&v.pixel) {
            if px % w < w / 2 {
                p.part = 0;
                p.rgb = [0, 0, 0];
            }
        }
        for y in 0..v.labels.height {
            for x in 0..w / 2 {
                v.labels.set(x, y, 0);
            }
        }
    }
    let unseen: Vec<usize> = views[0]
        .pixel
        .iter()
        .enumerate()
        .filter(|(_, &px)| px % views[0].camera.depth.width < views[0].camera.depth.width / 2)
        .map(|(i, _)| i)
        .collect();
    let unseen_body = unseen.iter().filter(|&&i| views[0].truth[i].0 != 0).count();
    assert!(unseen_body > 500, "the test needs unseen body points: {unseen_body}");
    let score = |cfg: &FuseConfig| {
        let f = fuse(views.clone(), cfg);
        let cloud = f.out.labelled_cloud(&f.inputs());
        let (mut right, mut wrong_part, mut onto_background) = (0usize, 0usize, 0usize);
        for &i in &unseen {
            let (p, t) = (cloud.points[i].part, views[0].truth[i].0);
            match (p != 0, t != 0) {
                (true, true) if p == t => right += 1,
                (true, true) => wrong_part += 1,
                (true, false) => onto_background += 1,
                _ => {}
            }
        }
        let (with, _) = f.body_ious();
        (right, wrong_part, onto_background, with, f.out.stats.label_transferred)
    };
    // These 320×240 cameras 3.5 m away sample the surface every ~1.3 cm (the default 1-cm cell
    // is for the simulator's 512×424 depth at 2-3 m): cells of 3 cm.
    let on = score(&FuseConfig {
        label_transfer_cell_m: 0.03,
        ..Default::default()
    });
    let off = score(&FuseConfig {
        label_transfer_cell_m: 0.0,
        ..Default::default()
    });
    eprintln!(
        "label completion: unseen body {unseen_body}; (right, wrong part, onto background, body IoU, transferred) on {on:?}, off {off:?}"
    );
    assert_eq!(
        (off.0, off.1, off.2, off.4),
        (0, 0, 0, 0),
        "without completion nothing is relabelled"
    );
    // Box people seen from 120° apart share only their sides: ~9 % of what camera 0 alone saw
    // is also seen (and labelled) by another camera.
    assert!(on.0 * 20 >= unseen_body, "too few completed: {} of {unseen_body}", on.0);
    assert!((on.1 + on.2) * 8 <= on.0, "completion errors (floor cells under the feet): {on:?}");
    assert!(on.3 > off.3 + 1.0, "body IoU {} with completion vs {} without", on.3, off.3);
}

#[test]
fn two_people_side_by_side_in_every_view_stay_two_persons() {
    // A standing person and a crouching one 0.35 m beside them: in each of three views the
    // crouching person's box lies inside the standing one's grown box. Two boxes of one view
    // with a head and a torso each are two people (before: merged into one person).
    use bodyfuse::fuse::boxes::{merge_boxes, ViewBoxes};
    use bodyfuse::fuse::PersonBox3;
    let person = |x: f64, heights: &[(Part, f64, f64)], cam: u8, det: usize| {
        let centres: Vec<PartCentre> = heights
            .iter()
            .map(|&(part, dx, z)| PartCentre {
                part: part as u8,
                p_world: Point3::new(x + dx, 0.0, z),
                pixel: [0.0, 0.0],
                detection: det,
                camera_index: cam,
            })
            .collect();
        let (lo, hi) = (Point3::new(x - 0.2, -0.1, 0.05), Point3::new(x + 0.2, 0.1, heights[0].2));
        let mean = centres.iter().map(|c| c.p_world.coords).sum::<Vector3>() / centres.len() as f64;
        PersonBox3 {
            p_min: lo,
            p_max: hi,
            p_mean: Point3::from(mean),
            centres,
            cameras: vec![cam],
        }
    };
    let standing = [
        (Part::Head, 0.0, 1.7),
        (Part::Torso, 0.0, 1.25),
        (Part::UpperArmLeft, 0.2, 1.3),
        (Part::UpperArmRight, -0.2, 1.3),
        (Part::UpperLegLeft, 0.1, 0.7),
        (Part::FootLeft, 0.1, 0.05),
    ];
    let crouching = [
        (Part::Head, 0.0, 1.2),
        (Part::Torso, 0.0, 0.85),
        (Part::UpperLegLeft, 0.05, 0.45),
        (Part::FootLeft, 0.05, 0.05),
    ];
    let views: Vec<ViewBoxes> = (0..3u8)
        .map(|cam| ViewBoxes {
            camera_index: cam,
            boxes: vec![person(0.0, &standing, cam, 0), person(0.35, &crouching, cam, 1)],
            contours: 9,
            without_detection: 0,
            without_depth: 0,
            outliers: 0,
        })
        .collect();
    let merged = merge_boxes(&views, &FuseConfig::default());
    assert_eq!(merged.len(), 2, "{merged:#?}");
    let heads: Vec<usize> = merged
        .iter()
        .map(|b| b.centres.iter().filter(|c| c.part == Part::Head as u8).count())
        .collect();
    assert_eq!(heads, vec![3, 3], "each person has its own head from each view");
}

#[test]
fn merging_joins_each_view_box_to_the_nearest_person_first() {
    use bodyfuse::fuse::boxes::{merge_boxes, ViewBoxes};
    use bodyfuse::fuse::PersonBox3;
    let centre = |part: Part, p: [f64; 3], cam: u8| PartCentre {
        part: part as u8,
        p_world: Point3::new(p[0], p[1], p[2]),
        pixel: [0.0, 0.0],
        detection: 0,
        camera_index: cam,
    };
    let boxed = |centres: Vec<PartCentre>| {
        let mut lo = centres[0].p_world;
        let mut hi = lo;
        for c in &centres {
            lo = lo.inf(&c.p_world);
            hi = hi.sup(&c.p_world);
        }
        PersonBox3 {
            p_min: lo,
            p_max: hi,
            p_mean: nalgebra::center(&lo, &hi),
            cameras: vec![centres[0].camera_index],
            centres,
        }
    };
    use Part::*;
    // A stands at y = 0.3; B crouches in front at y ≈ 0 (box means 0.45 m apart).
    let a_full = |cam| {
        let mut c = vec![
            centre(Head, [0.0, 0.3, 1.6], cam),
            centre(Torso, [0.0, 0.3, 1.2], cam),
            centre(UpperArmLeft, [0.2, 0.3, 1.35], cam),
            centre(UpperArmRight, [-0.2, 0.3, 1.35], cam),
        ];
        c.extend([
            centre(LowerArmLeft, [0.25, 0.3, 1.05], cam),
            centre(LowerArmRight, [-0.25, 0.3, 1.05], cam),
            centre(UpperLegLeft, [0.1, 0.3, 0.75], cam),
            centre(UpperLegRight, [-0.1, 0.3, 0.75], cam),
            centre(LowerLegLeft, [0.1, 0.3, 0.35], cam),
            centre(LowerLegRight, [-0.1, 0.3, 0.35], cam),
        ]);
        c
    };
    let a_upper = |cam| a_full(cam)[..4].to_vec();
    let b = |cam| {
        vec![
            centre(Head, [0.0, -0.05, 1.0], cam),
            centre(Torso, [0.0, -0.05, 0.7], cam),
            centre(UpperArmLeft, [0.2, -0.05, 0.8], cam),
            centre(UpperArmRight, [-0.2, -0.05, 0.8], cam),
            centre(LowerArmLeft, [0.25, -0.05, 0.55], cam),
            centre(LowerArmRight, [-0.25, -0.05, 0.55], cam),
            centre(UpperLegLeft, [0.1, 0.05, 0.45], cam),
            centre(UpperLegRight, [-0.1, 0.05, 0.45], cam),
            centre(LowerLegLeft, [0.1, 0.1, 0.25], cam),
            centre(LowerLegRight, [-0.1, 0.1, 0.25], cam),
        ]
    };
    let view = |cam: u8, boxes: Vec<PersonBox3>| ViewBoxes {
        camera_index: cam,
        boxes,
        contours: 0,
        without_detection: 0,
        without_depth: 0,
        outliers: 0,
    };
    // Camera 0 sees B whole and only A's upper body (A's legs hidden behind B); camera 1 sees A
    // whole, camera 2 sees B. Box by box, largest first, B's box from camera 0 would join A's
    // from camera 1 (means 0.45 m apart, B inside A's grown box) before A's upper body could.
    let views = vec![
        view(0, vec![boxed(b(0)), boxed(a_upper(0))]),
        view(1, vec![boxed(a_full(1))]),
        view(2, vec![boxed(b(2))]),
    ];
    let merged = merge_boxes(&views, &FuseConfig::default());
    assert_eq!(merged.len(), 2, "{merged:#?}");
    for m in &merged {
        let of_a = m.centres.iter().filter(|c| c.p_world.y == 0.3).count();
        assert!(of_a == 0 || of_a == m.centres.len(), "a box mixes the two people: {m:#?}");
    }
    let a = merged.iter().find(|m| m.centres[0].p_world.y == 0.3).unwrap();
    assert_eq!(a.cameras, vec![0, 1], "A is seen by cameras 0 and 1");

    // A view box widened by a stray centre (a neighbour's arm taken for its own) has its mean
    // 0.45 m from the neighbour's box: their shared parts, 0.9 m apart, keep them two people.
    let stray = vec![
        centre(Head, [0.0, 0.0, 1.7], 0),
        centre(Torso, [0.0, 0.0, 1.3], 0),
        centre(LowerArmRight, [0.9, 0.0, 1.0], 0),
    ];
    // The neighbour, seen by camera 1 from the waist up: inside the widened box.
    let other = vec![centre(Head, [0.9, 0.0, 1.7], 1), centre(Torso, [0.9, 0.0, 1.3], 1)];
    let (sb, ob) = (boxed(stray), boxed(other));
    assert!((sb.p_mean - ob.p_mean).norm() < FuseConfig::default().merge_distance_m);
    let merged = merge_boxes(&[view(0, vec![sb]), view(1, vec![ob])], &FuseConfig::default());
    assert_eq!(merged.len(), 2, "{merged:#?}");
}
