//! The paper's five objects: length, radius profile and mass distribution, from which the
//! centre of mass and the moment of inertia follow.
//!
//! Body frame: origin at the geometric centre, `u` along the axis from the red marker's end
//! (`u = -length/2`) to the green marker's end (`u = +length/2`).

/// A solid cylindrical piece of the object between `u0_m` and `u1_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    /// Start along the axis, metres.
    pub u0_m: f64,
    /// End along the axis, metres.
    pub u1_m: f64,
    /// Radius, metres.
    pub radius_m: f64,
    /// Mass, kilograms (spread uniformly over the piece).
    pub mass_kg: f64,
}

/// A point-like mass on the axis (e.g. the pen's detachable weight).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMass {
    /// Position along the axis, metres.
    pub u_m: f64,
    /// Mass, kilograms.
    pub mass_kg: f64,
}

/// One object of the paper's experiments.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSpec {
    /// Name used in plans (`pen1`, ...).
    pub name: &'static str,
    /// Overall length, metres.
    pub length_m: f64,
    /// The body, red end first.
    pub pieces: Vec<Piece>,
    /// Extra masses inside the body.
    pub point_masses: Vec<PointMass>,
    /// Axial positions of the red and green markers, metres.
    pub marker_u_m: [f64; 2],
    /// Marker sphere radius, metres.
    pub marker_radius_m: f64,
    /// True when the object lies in the slot with its red end towards the hand's +x (pen 3 is
    /// pen 2 put in the other way round).
    pub flipped: bool,
    /// Base colour of the body, linear RGB.
    pub color: [f32; 3],
    /// How much less repeatably than a pen the object sits in its slot (scales the grasp
    /// placement noise): irregular shapes seat worse.
    pub placement_noise_scale: f64,
}

/// Mass properties derived from an [`ObjectSpec`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Total mass, kilograms.
    pub mass_kg: f64,
    /// Centre of mass along the axis, metres (body frame).
    pub com_u_m: f64,
    /// Moment of inertia about an axis through the centre of mass perpendicular to the
    /// object's axis, kg m^2.
    pub inertia_perp_kgm2: f64,
}

impl ObjectSpec {
    /// Radius of the body at axial position `u_m` (0 outside the body).
    pub fn radius_at(&self, u_m: f64) -> f64 {
        self.pieces
            .iter()
            .filter(|p| u_m >= p.u0_m && u_m <= p.u1_m)
            .map(|p| p.radius_m)
            .fold(0.0, f64::max)
    }

    /// Largest radius over `[u0_m, u1_m]`.
    pub fn max_radius_over(&self, u0_m: f64, u1_m: f64) -> f64 {
        self.pieces
            .iter()
            .filter(|p| p.u1_m >= u0_m && p.u0_m <= u1_m)
            .map(|p| p.radius_m)
            .fold(0.0, f64::max)
    }

    /// Mass, centre of mass and perpendicular moment of inertia (solid cylinders plus points).
    pub fn mass_properties(&self) -> MassProperties {
        let mut m = 0.0;
        let mut mu = 0.0;
        for p in &self.pieces {
            m += p.mass_kg;
            mu += p.mass_kg * 0.5 * (p.u0_m + p.u1_m);
        }
        for p in &self.point_masses {
            m += p.mass_kg;
            mu += p.mass_kg * p.u_m;
        }
        let com = mu / m;
        let mut inertia = 0.0;
        for p in &self.pieces {
            let len = p.u1_m - p.u0_m;
            let c = 0.5 * (p.u0_m + p.u1_m) - com;
            inertia += p.mass_kg * (3.0 * p.radius_m * p.radius_m + len * len) / 12.0;
            inertia += p.mass_kg * c * c;
        }
        for p in &self.point_masses {
            inertia += p.mass_kg * (p.u_m - com).powi(2);
        }
        MassProperties {
            mass_kg: m,
            com_u_m: com,
            inertia_perp_kgm2: inertia,
        }
    }
}

const PEN_BLUE: [f32; 3] = [0.08, 0.16, 0.55];

/// The pen body shared by pens 1-3: 304 mm, radius 4.25 mm, 26 g, the green half heavier
/// (cartridge and cap) so that its own centre of mass sits 16 mm towards the green end.
fn pen_body() -> Vec<Piece> {
    vec![
        Piece {
            u0_m: -0.152,
            u1_m: 0.0,
            radius_m: 0.00425,
            mass_kg: 0.01023,
        },
        Piece {
            u0_m: 0.0,
            u1_m: 0.152,
            radius_m: 0.00425,
            mass_kg: 0.01577,
        },
    ]
}

/// Pen 1: the pen body plus its 12 g detachable weight 35 mm towards the red end, which
/// balances it: 38 g, centre of mass at the centre.
pub fn pen1() -> ObjectSpec {
    ObjectSpec {
        name: "pen1",
        length_m: 0.304,
        pieces: pen_body(),
        point_masses: vec![PointMass {
            u_m: -0.035,
            mass_kg: 0.012,
        }],
        marker_u_m: [-0.138, 0.138],
        marker_radius_m: 0.006,
        flipped: false,
        color: PEN_BLUE,
        placement_noise_scale: 1.0,
    }
}

/// Pen 2: pen 1 without the weight near the red end: 26 g, centre of mass 16 mm towards green.
pub fn pen2() -> ObjectSpec {
    ObjectSpec {
        name: "pen2",
        point_masses: Vec::new(),
        ..pen1()
    }
}

/// Pen 3: pen 2 placed the other way round, so its centre of mass is on the other side.
pub fn pen3() -> ObjectSpec {
    ObjectSpec {
        name: "pen3",
        flipped: true,
        ..pen2()
    }
}

/// Brush: 352 mm, 42 g, thickness 6.7 to 21.3 mm; a thin handle and a heavy head at the green
/// end, centre of mass about 19 mm towards the head.
pub fn brush() -> ObjectSpec {
    ObjectSpec {
        name: "brush",
        length_m: 0.352,
        pieces: vec![
            Piece {
                u0_m: -0.176,
                u1_m: -0.100,
                radius_m: 0.00335,
                mass_kg: 0.004,
            },
            Piece {
                u0_m: -0.100,
                u1_m: 0.040,
                radius_m: 0.0050,
                mass_kg: 0.020,
            },
            Piece {
                u0_m: 0.040,
                u1_m: 0.176,
                radius_m: 0.01065,
                mass_kg: 0.018,
            },
        ],
        point_masses: Vec::new(),
        marker_u_m: [-0.160, 0.160],
        marker_radius_m: 0.006,
        flipped: false,
        color: [0.45, 0.25, 0.10],
        placement_noise_scale: 1.5,
    }
}

/// Screwdriver: 216 mm, 38 g, radius 3.8 mm (steel shaft, red end) to 20.5 mm (handle, green
/// end); centre of mass about 24 mm towards the handle. The red marker is threaded on the shaft
/// 10 mm from its tip; the green one sits on top of the handle 15 mm from its end, where the
/// camera above sees it (inside the end piece, where it once sat, no camera could).
pub fn screwdriver() -> ObjectSpec {
    ObjectSpec {
        name: "screwdriver",
        length_m: 0.216,
        pieces: vec![
            Piece {
                u0_m: -0.108,
                u1_m: 0.025,
                radius_m: 0.0038,
                mass_kg: 0.015,
            },
            Piece {
                u0_m: 0.025,
                u1_m: 0.100,
                radius_m: 0.0205,
                mass_kg: 0.021,
            },
            Piece {
                u0_m: 0.100,
                u1_m: 0.108,
                radius_m: 0.012,
                mass_kg: 0.002,
            },
        ],
        point_masses: Vec::new(),
        marker_u_m: [-0.098, 0.085],
        marker_radius_m: 0.006,
        flipped: false,
        color: [0.85, 0.55, 0.05],
        placement_noise_scale: 2.0,
    }
}

/// Looks an object up by its plan name.
pub fn by_name(name: &str) -> Option<ObjectSpec> {
    match name {
        "pen1" => Some(pen1()),
        "pen2" => Some(pen2()),
        "pen3" => Some(pen3()),
        "brush" => Some(brush()),
        "screwdriver" => Some(screwdriver()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_masses_and_centres_of_mass() {
        let p1 = pen1().mass_properties();
        let p2 = pen2().mass_properties();
        assert!((p1.mass_kg - 0.038).abs() < 1e-6);
        assert!((p2.mass_kg - 0.026).abs() < 1e-6);
        assert!(p1.com_u_m.abs() < 0.001, "pen 1 balanced: {}", p1.com_u_m);
        assert!(
            p2.com_u_m > 0.010,
            "pen 2 heavier towards green: {}",
            p2.com_u_m
        );
        assert!((brush().mass_properties().mass_kg - 0.042).abs() < 1e-6);
        assert!((screwdriver().mass_properties().mass_kg - 0.038).abs() < 1e-6);
        assert!(screwdriver().mass_properties().com_u_m > 0.015);
    }
}
