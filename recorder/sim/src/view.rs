//! The simulated camera: where it looks from, and the scene it sees at an instant.

use super::physics::{FLOOR_DEPTH_M, Physics};
use super::scene::{Background, Capsule, Material, Scene, Sphere};
use softspin_schemas::camera::{Intrinsics, Transform};

/// RealSense D435-like colour intrinsics at 640x480 (depth is aligned to colour).
pub const INTRINSICS: Intrinsics = Intrinsics::D435_640X480;

/// Height of the camera's optical centre above m3's pad, metres; the camera looks straight
/// down m3, so its z axis points at m3 and is parallel to it.
pub const CAMERA_HEIGHT_M: f64 = 0.42;

/// Hand frame point to the default camera's optical frame (`x` right, `y` down, `z` forward).
pub fn camera_from_hand(p: [f64; 3]) -> [f64; 3] {
    [p[0], -p[1], CAMERA_HEIGHT_M - p[2]]
}

/// Hand frame direction to the default camera's optical frame.
pub fn camera_from_hand_dir(d: [f64; 3]) -> [f64; 3] {
    [d[0], -d[1], -d[2]]
}

/// `hand_from_camera` of the default camera as a transform (the hand frame is the world
/// frame of a simulated trial).
pub fn world_from_camera() -> Transform {
    // Rotation diag(1, -1, -1) is 180 degrees about x: quaternion (1, 0, 0, 0).
    Transform {
        translation_m: [0.0, 0.0, CAMERA_HEIGHT_M],
        rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
    }
}

/// The simulated camera: its image size and intrinsics, and where it sits relative to the
/// default placement (0.42 m above m3's pad, looking straight down it). A lab's camera sits
/// where its mount put it; moving this one tests the scoring's calibration where the default
/// fingertip box is wrong. The default is the rig every golden trial was recorded on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimCamera {
    /// Image size and pinhole intrinsics of the aligned colour and depth images.
    pub intrinsics: Intrinsics,
    /// The camera's shift from the default placement, metres, along the default camera's own
    /// optical axes (`x` right, `y` down, `z` forward: `[0, 0, -0.06]` is 6 cm further away).
    pub shift_m: [f64; 3],
    /// The camera's rotation about its own `x`, `y`, `z` axes after the shift, degrees
    /// (applied in that order; `[10, 0, 0]` tilts it 10 degrees so it looks further down the
    /// image's `y`).
    pub tilt_deg: [f64; 3],
    /// How the camera makes its frames: instant and ideal, or as a D435 does.
    pub model: crate::d435::CameraModel,
}

impl Default for SimCamera {
    fn default() -> Self {
        SimCamera {
            intrinsics: INTRINSICS,
            shift_m: [0.0; 3],
            tilt_deg: [0.0; 3],
            model: crate::d435::CameraModel::Ideal,
        }
    }
}

/// A D435's colour stream at 848x480 (a crop of its 16:9 modes): the same focal length as at
/// 640x480, a wider view.
pub const D435_848X480: Intrinsics = Intrinsics {
    width: 848,
    height: 480,
    fx: 615.0,
    fy: 615.0,
    cx: 424.0,
    cy: 240.0,
};

/// Rows of a 3x3 rotation matrix.
type Rotation = [[f64; 3]; 3];

fn mat_mul(a: &Rotation, b: &Rotation) -> Rotation {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn mat_vec(a: &Rotation, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn transpose(a: &Rotation) -> Rotation {
    [0, 1, 2].map(|i| [a[0][i], a[1][i], a[2][i]])
}

/// Rotation about the x, then y, then z axis of the rotated frame, degrees.
fn rotation_xyz_deg(deg: [f64; 3]) -> Rotation {
    let [a, b, c] = deg.map(f64::to_radians);
    let rx = [
        [1.0, 0.0, 0.0],
        [0.0, a.cos(), -a.sin()],
        [0.0, a.sin(), a.cos()],
    ];
    let ry = [
        [b.cos(), 0.0, b.sin()],
        [0.0, 1.0, 0.0],
        [-b.sin(), 0.0, b.cos()],
    ];
    let rz = [
        [c.cos(), -c.sin(), 0.0],
        [c.sin(), c.cos(), 0.0],
        [0.0, 0.0, 1.0],
    ];
    mat_mul(&mat_mul(&rx, &ry), &rz)
}

/// The default camera's `hand_from_camera` rotation: 180 degrees about x.
const HAND_FROM_DEFAULT_CAMERA: Rotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];

impl SimCamera {
    /// A D435-like colour camera of `width` x `height` pixels: the focal length of its
    /// 640x480 mode scaled with the height (so 848x480 keeps it), the principal point at the
    /// centre. 640x480 gives [`INTRINSICS`] exactly.
    pub fn d435_intrinsics(width: u32, height: u32) -> Intrinsics {
        let f = INTRINSICS.fx * f64::from(height) / f64::from(INTRINSICS.height);
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
        }
    }

    /// True for the default placement (the one every existing trial was recorded with).
    pub fn is_default_pose(&self) -> bool {
        self.shift_m == [0.0; 3] && self.tilt_deg == [0.0; 3]
    }

    /// `hand_from_camera` rotation (rows) and the camera's centre in the hand frame, metres.
    fn hand_from_camera(&self) -> (Rotation, [f64; 3]) {
        let r = mat_mul(&HAND_FROM_DEFAULT_CAMERA, &rotation_xyz_deg(self.tilt_deg));
        let shift = mat_vec(&HAND_FROM_DEFAULT_CAMERA, self.shift_m);
        (r, [shift[0], shift[1], CAMERA_HEIGHT_M + shift[2]])
    }

    /// Hand frame point to this camera's optical frame.
    pub fn camera_from_hand(&self, p: [f64; 3]) -> [f64; 3] {
        if self.is_default_pose() {
            return camera_from_hand(p);
        }
        let (r, c) = self.hand_from_camera();
        mat_vec(&transpose(&r), [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
    }

    /// Hand frame direction to this camera's optical frame.
    pub fn camera_from_hand_dir(&self, d: [f64; 3]) -> [f64; 3] {
        if self.is_default_pose() {
            return camera_from_hand_dir(d);
        }
        let (r, _) = self.hand_from_camera();
        mat_vec(&transpose(&r), d)
    }

    /// `hand_from_camera` as a transform: the trial's `/tf` (the hand frame is the world frame
    /// of a simulated trial).
    pub fn world_from_camera(&self) -> Transform {
        if self.is_default_pose() {
            return world_from_camera();
        }
        let (r, c) = self.hand_from_camera();
        let cols = [0, 1, 2].map(|j| [r[0][j], r[1][j], r[2][j]]);
        Transform {
            translation_m: c,
            rotation_xyzw: crate::rig::quat_from_axes(cols[0], cols[1], cols[2]),
        }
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

/// Everything the default camera sees at the physics' current instant.
pub fn scene(physics: &Physics) -> Scene {
    scene_from(physics, &SimCamera::default())
}

/// Everything `camera` sees at the physics' current instant.
pub fn scene_from(physics: &Physics, camera: &SimCamera) -> Scene {
    let camera_from_hand = |p| camera.camera_from_hand(p);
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
    let (floor_normal, floor_offset_m, light_dir) = if camera.is_default_pose() {
        (
            [0.0, 0.0, 1.0],
            CAMERA_HEIGHT_M + FLOOR_DEPTH_M,
            [l[0] / n, l[1] / n, l[2] / n],
        )
    } else {
        // The floor (hand z = -FLOOR_DEPTH_M) and the light are fixed in the hand frame.
        let normal = camera.camera_from_hand_dir([0.0, 0.0, -1.0]);
        let on_floor = camera.camera_from_hand([0.0, 0.0, -FLOOR_DEPTH_M]);
        let offset = normal[0] * on_floor[0] + normal[1] * on_floor[1] + normal[2] * on_floor[2];
        let light_hand = camera_from_hand_dir([l[0] / n, l[1] / n, l[2] / n]);
        (normal, offset, camera.camera_from_hand_dir(light_hand))
    };
    Scene {
        capsules,
        spheres,
        background: Background {
            normal: floor_normal,
            offset_m: floor_offset_m,
            checker_m: 0.03,
            colors: [[0.55, 0.55, 0.52], [0.40, 0.40, 0.38]],
        },
        light_dir,
    }
}
