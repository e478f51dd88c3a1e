//! What the renderer draws: primitives in the camera's optical frame (metres, +z forward,
//! +x right, +y down), each with a material.

/// Surface kinds; the object mask is every pixel whose nearest hit is `Object`, `MarkerRed`
/// or `MarkerGreen`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// The object's body (pen barrel, brush, screwdriver).
    Object,
    /// Red spherical marker.
    MarkerRed,
    /// Green spherical marker.
    MarkerGreen,
    /// Soft silicone finger.
    Finger,
    /// Hand base plate.
    HandBase,
}

impl Material {
    /// True for surfaces that belong to the object (and so to its mask).
    pub fn is_object(self) -> bool {
        matches!(
            self,
            Material::Object | Material::MarkerRed | Material::MarkerGreen
        )
    }
}

/// A cylinder with hemispherical caps from `a_m` to `b_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// First end, camera frame, metres.
    pub a_m: [f64; 3],
    /// Second end, camera frame, metres.
    pub b_m: [f64; 3],
    /// Radius, metres.
    pub radius_m: f64,
    /// Surface.
    pub material: Material,
    /// Base colour, linear 0..1 RGB.
    pub color: [f32; 3],
}

/// A sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre, camera frame, metres.
    pub center_m: [f64; 3],
    /// Radius, metres.
    pub radius_m: f64,
    /// Surface.
    pub material: Material,
    /// Base colour, linear 0..1 RGB.
    pub color: [f32; 3],
}

/// The background: a plane `n . p = d` (camera frame) with a checker texture, e.g. the cage floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Background {
    /// Unit normal, camera frame.
    pub normal: [f64; 3],
    /// Plane offset, metres (`normal . p = offset_m`).
    pub offset_m: f64,
    /// Checker square size, metres.
    pub checker_m: f64,
    /// The two checker colours, linear 0..1 RGB.
    pub colors: [[f32; 3]; 2],
}

/// Everything in view at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Capsules (object segments, finger segments, hand base).
    pub capsules: Vec<Capsule>,
    /// Spheres (markers, fingertips).
    pub spheres: Vec<Sphere>,
    /// Background plane.
    pub background: Background,
    /// Unit direction towards the light, camera frame.
    pub light_dir: [f64; 3],
}

impl Scene {
    /// The same scene seen from a camera at `origin_m` (this camera's frame, metres) with the
    /// same orientation: every point moves by `-origin_m`.
    pub fn translated(&self, origin_m: [f64; 3]) -> Scene {
        let mv = |p: [f64; 3]| [p[0] - origin_m[0], p[1] - origin_m[1], p[2] - origin_m[2]];
        let n = self.background.normal;
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let along = if len > 0.0 && len.is_finite() {
            (n[0] * origin_m[0] + n[1] * origin_m[1] + n[2] * origin_m[2]) / len
        } else {
            0.0
        };
        Scene {
            capsules: self
                .capsules
                .iter()
                .map(|c| Capsule {
                    a_m: mv(c.a_m),
                    b_m: mv(c.b_m),
                    ..*c
                })
                .collect(),
            spheres: self
                .spheres
                .iter()
                .map(|s| Sphere {
                    center_m: mv(s.center_m),
                    ..*s
                })
                .collect(),
            background: Background {
                offset_m: self.background.offset_m - along * len,
                ..self.background
            },
            light_dir: self.light_dir,
        }
    }
}
