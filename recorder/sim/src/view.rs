//! The simulated camera: where it looks from, and the scene it sees at an instant.

use super::physics::{FLOOR_DEPTH_M, Physics};
use super::scene::{Background, Capsule, Material, Scene, Sphere};
use softspin_schemas::camera::{Intrinsics, Transform};

/// RealSense D435-like colour intrinsics at 640x480 (depth is aligned to colour).
pub const INTRINSICS: Intrinsics = Intrinsics::D435_640X480;

/// Height of the camera's optical centre above m3's pad, metres; the camera looks straight
/// down m3, so its z axis points at m3 and is parallel to it.
pub const CAMERA_HEIGHT_M: f64 = 0.42;

/// Hand frame point to camera optical frame (`x` right, `y` down, `z` forward).
pub fn camera_from_hand(p: [f64; 3]) -> [f64; 3] {
    [p[0], -p[1], CAMERA_HEIGHT_M - p[2]]
}

/// Hand frame direction to camera optical frame.
pub fn camera_from_hand_dir(d: [f64; 3]) -> [f64; 3] {
    [d[0], -d[1], -d[2]]
}

/// `hand_from_camera` as a transform (the hand frame is the world frame of a simulated trial).
pub fn world_from_camera() -> Transform {
    // Rotation diag(1, -1, -1) is 180 degrees about x: quaternion (1, 0, 0, 0).
    Transform {
        translation_m: [0.0, 0.0, CAMERA_HEIGHT_M],
        rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
    }
}

/// Projects a camera-frame point to pixels.
pub fn project(p_cam: [f64; 3], k: &Intrinsics) -> [f64; 2] {
    [
        k.fx * p_cam[0] / p_cam[2] + k.cx,
        k.fy * p_cam[1] / p_cam[2] + k.cy,
    ]
}

const SILICONE: [f32; 3] = [0.80, 0.82, 0.78];
const RED: [f32; 3] = [0.85, 0.05, 0.04];
const GREEN: [f32; 3] = [0.05, 0.75, 0.10];
const FINGER_RADIUS_M: f64 = 0.007;

/// Marker centres in the hand frame, metres: spheres sitting on the object's top surface.
pub fn marker_centres(physics: &Physics) -> [[f64; 3]; 2] {
    let (origin, ax, up) = physics.object_frame();
    let obj = &physics.object;
    obj.marker_u_m.map(|u| {
        let lift = obj.radius_at(u);
        [
            origin[0] + ax[0] * u + up[0] * lift,
            origin[1] + ax[1] * u + up[1] * lift,
            origin[2] + ax[2] * u + up[2] * lift,
        ]
    })
}

/// Everything the camera sees at the physics' current instant.
pub fn scene(physics: &Physics) -> Scene {
    let mut capsules = Vec::new();
    let mut spheres = Vec::new();
    let (origin, ax, _up) = physics.object_frame();
    let obj = &physics.object;
    let at = |u: f64| {
        camera_from_hand([
            origin[0] + ax[0] * u,
            origin[1] + ax[1] * u,
            origin[2] + ax[2] * u,
        ])
    };
    let last = obj.pieces.len().saturating_sub(1);
    for (i, p) in obj.pieces.iter().enumerate() {
        // Only the object's two ends are rounded: shorten those by the radius so the caps end
        // where the object does; inner joints overlap instead of leaving a notch.
        let inset = p.radius_m.min(0.45 * (p.u1_m - p.u0_m));
        let a = if i == 0 { p.u0_m + inset } else { p.u0_m };
        let b = if i == last { p.u1_m - inset } else { p.u1_m };
        capsules.push(Capsule {
            a_m: at(a),
            b_m: at(b),
            radius_m: p.radius_m,
            material: Material::Object,
            color: obj.color,
        });
    }
    let markers = marker_centres(physics);
    for (c, (mat, col)) in markers
        .iter()
        .zip([(Material::MarkerRed, RED), (Material::MarkerGreen, GREEN)])
    {
        spheres.push(Sphere {
            center_m: camera_from_hand(*c),
            radius_m: obj.marker_radius_m,
            material: mat,
            color: col,
        });
    }
    let hp = &physics.hand_params;
    for f in 0..3 {
        let tip = physics.hand.tip_m(hp, f);
        let home = physics.hand.home_m[f];
        let base = [home[0], home[1], home[2] - hp.finger_length_m];
        let bx = physics.hand.bend_rad[2 * f + 1];
        let by = -physics.hand.bend_rad[2 * f];
        let (dx, dy, dz) = super::hand::bend_offset(hp.finger_length_m * 0.5, bx * 0.5, by * 0.5);
        let mid = [
            base[0] + dx,
            base[1] + dy,
            base[2] + hp.finger_length_m * 0.5 + dz,
        ];
        let (end, radius) = if f == 2 {
            ([tip[0], tip[1], tip[2] - hp.pad_radius_m], hp.pad_radius_m)
        } else {
            (tip, FINGER_RADIUS_M)
        };
        for (a, b) in [(base, mid), (mid, end)] {
            capsules.push(Capsule {
                a_m: camera_from_hand(a),
                b_m: camera_from_hand(b),
                radius_m: radius,
                material: Material::Finger,
                color: SILICONE,
            });
        }
        if f < 2 {
            spheres.push(Sphere {
                center_m: camera_from_hand(tip),
                radius_m: hp.tip_radius_m,
                material: Material::Finger,
                color: SILICONE,
            });
        }
    }
    let base_z = -hp.finger_length_m - 0.02;
    capsules.push(Capsule {
        a_m: camera_from_hand([-0.07, 0.005, base_z]),
        b_m: camera_from_hand([0.07, 0.005, base_z]),
        radius_m: 0.022,
        material: Material::HandBase,
        color: [0.18, 0.18, 0.20],
    });
    let l = [-0.3f64, -0.5, -0.8];
    let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    Scene {
        capsules,
        spheres,
        background: Background {
            normal: [0.0, 0.0, 1.0],
            offset_m: CAMERA_HEIGHT_M + FLOOR_DEPTH_M,
            checker_m: 0.03,
            colors: [[0.55, 0.55, 0.52], [0.40, 0.40, 0.38]],
        },
        light_dir: [l[0] / n, l[1] / n, l[2] / n],
    }
}
