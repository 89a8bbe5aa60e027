//! Small 2-D vector, pose and angle helpers.
//!
//! Every transcendental function goes through `libm`, like rail-core, so a trajectory is
//! bit-identical on every platform and not only on one machine's libc.

/// A 2-D point or vector in metres (world frame: x east, y north, angles CCW from +x).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct V2 {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
}

impl V2 {
    /// A new vector.
    #[inline]
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// The unit vector at `angle` radians.
    #[inline]
    pub fn from_angle(angle: f64) -> Self {
        Self { x: cos(angle), y: sin(angle) }
    }
    /// Dot product.
    #[inline]
    pub fn dot(self, o: V2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z of the cross product (positive when `o` is CCW of `self`).
    #[inline]
    pub fn cross(self, o: V2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Euclidean length.
    #[inline]
    pub fn norm(self) -> f64 {
        libm::sqrt(self.dot(self))
    }
    /// Squared length.
    #[inline]
    pub fn norm2(self) -> f64 {
        self.dot(self)
    }
    /// The vector turned +90 degrees (to the left).
    #[inline]
    pub fn perp(self) -> V2 {
        V2::new(-self.y, self.x)
    }
    /// Angle of the vector, radians in (-pi, pi].
    #[inline]
    pub fn angle(self) -> f64 {
        libm::atan2(self.y, self.x)
    }
}

impl core::ops::Add for V2 {
    type Output = V2;
    #[inline]
    fn add(self, o: V2) -> V2 {
        V2::new(self.x + o.x, self.y + o.y)
    }
}
impl core::ops::Sub for V2 {
    type Output = V2;
    #[inline]
    fn sub(self, o: V2) -> V2 {
        V2::new(self.x - o.x, self.y - o.y)
    }
}
impl core::ops::Mul<f64> for V2 {
    type Output = V2;
    #[inline]
    fn mul(self, k: f64) -> V2 {
        V2::new(self.x * k, self.y * k)
    }
}
impl core::ops::Neg for V2 {
    type Output = V2;
    #[inline]
    fn neg(self) -> V2 {
        V2::new(-self.x, -self.y)
    }
}

/// A position with a heading (radians, CCW from +x).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Position, metres.
    pub pos: V2,
    /// Heading, radians.
    pub heading: f64,
}

impl Pose {
    /// A new pose.
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { pos: V2::new(x, y), heading }
    }
    /// Unit vector along the heading.
    #[inline]
    pub fn dir(&self) -> V2 {
        V2::from_angle(self.heading)
    }
    /// The point `fwd` metres ahead and `left` metres to the left of this pose.
    #[inline]
    pub fn offset(&self, fwd: f64, left: f64) -> V2 {
        let d = self.dir();
        self.pos + d * fwd + d.perp() * left
    }
    /// `p` in this pose's body frame (x forward, y left).
    #[inline]
    pub fn to_local(&self, p: V2) -> V2 {
        let d = self.dir();
        let r = p - self.pos;
        V2::new(r.dot(d), d.cross(r))
    }
}

/// `libm::sin`.
#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}
/// `libm::cos`.
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// Wrap an angle into (-pi, pi].
#[inline]
pub fn wrap(a: f64) -> f64 {
    use core::f64::consts::PI;
    if a > -PI && a <= PI {
        return a;
    }
    let mut r = a % (2.0 * PI);
    if r <= -PI {
        r += 2.0 * PI;
    } else if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// Clamp that maps NaN to `lo` (a NaN must never reach the integrator).
#[inline]
pub fn clampf(x: f64, lo: f64, hi: f64) -> f64 {
    if x >= hi {
        hi
    } else if x >= lo {
        x
    } else {
        lo
    }
}
