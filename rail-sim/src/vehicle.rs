//! The ego vehicle: a kinematic bicycle about the centre of gravity.

use crate::collision::Obb;
use crate::math::{clampf, wrap, Pose};
use rail_core::Action;

/// Physical parameters of the ego (MetaDrive's default vehicle and the paper's limits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleParams {
    /// Length, metres (4.515).
    pub length: f64,
    /// Width, metres (1.852).
    pub width: f64,
    /// Centre of gravity to front axle, metres (MetaDrive `front_tire_longitude` 1.05).
    pub lf: f64,
    /// Centre of gravity to rear axle, metres (`rear_tire_longitude` 1.17).
    pub lr: f64,
    /// Steering angle at `steer = +-1`, radians (0.35).
    pub max_steer: f64,
    /// Acceleration at `accel = +1`, m/s^2 (2.5).
    pub max_accel: f64,
    /// Deceleration at `accel = -1`, m/s^2 (4.0).
    pub max_brake: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self { length: 4.515, width: 1.852, lf: 1.05, lr: 1.17, max_steer: 0.35, max_accel: 2.5, max_brake: 4.0 }
    }
}

impl VehicleParams {
    /// Wheelbase, metres.
    pub fn wheelbase(&self) -> f64 {
        self.lf + self.lr
    }
    /// Physical acceleration for a normalised command in `[-1, 1]`.
    #[inline]
    pub fn accel_of(&self, a: f32) -> f64 {
        let a = a as f64;
        if a >= 0.0 {
            a * self.max_accel
        } else {
            a * self.max_brake
        }
    }
    /// Normalised command for a physical acceleration (saturated).
    #[inline]
    pub fn command_of(&self, accel: f64) -> f32 {
        let c = if accel >= 0.0 { accel / self.max_accel } else { accel / self.max_brake };
        clampf(c, -1.0, 1.0) as f32
    }
}

/// The true state of the ego.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EgoState {
    /// Pose of the centre.
    pub pose: Pose,
    /// Forward speed, m/s (`>= 0`; no reverse gear).
    pub speed: f64,
    /// Front-wheel steering angle, radians.
    pub steer: f64,
    /// Yaw rate, rad/s (left positive).
    pub yaw_rate: f64,
    /// Longitudinal acceleration actually achieved this step, m/s^2.
    pub accel_long: f64,
    /// Lateral (centripetal) acceleration, m/s^2 (left positive).
    pub accel_lat: f64,
    /// The saturated action applied last step.
    pub last_action: Action,
}

impl EgoState {
    /// At rest at `pose` with speed `speed`.
    pub fn new(pose: Pose, speed: f64) -> Self {
        Self { pose, speed, steer: 0.0, yaw_rate: 0.0, accel_long: 0.0, accel_lat: 0.0, last_action: Action::ZERO }
    }

    /// The ego's box.
    pub fn obb(&self, p: &VehicleParams) -> Obb {
        Obb::new(self.pose, p.length, p.width)
    }

    /// Advance `dt` seconds under `action` (already saturated), speed capped at `v_max`.
    ///
    /// Speed is integrated first and the pose with the mean speed and the midpoint heading
    /// (second order in `dt`), so a 10 Hz step stays accurate on the tight junction arcs.
    pub fn step(&mut self, action: Action, p: &VehicleParams, dt: f64, v_max: f64) {
        let delta = action.steer as f64 * p.max_steer;
        let a = p.accel_of(action.accel);
        let v0 = self.speed;
        let v1 = clampf(v0 + a * dt, 0.0, v_max);
        let v = 0.5 * (v0 + v1);
        let l = p.wheelbase();
        let beta = libm::atan(p.lr * libm::tan(delta) / l);
        let yaw_rate = v * libm::cos(beta) * libm::tan(delta) / l;
        let mid = self.pose.heading + 0.5 * yaw_rate * dt + beta;
        self.pose.pos.x += v * dt * libm::cos(mid);
        self.pose.pos.y += v * dt * libm::sin(mid);
        self.pose.heading = wrap(self.pose.heading + yaw_rate * dt);
        self.speed = v1;
        self.steer = delta;
        self.yaw_rate = yaw_rate;
        self.accel_long = (v1 - v0) / dt;
        self.accel_lat = v1 * yaw_rate;
        self.last_action = action;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_acceleration_and_caps() {
        let p = VehicleParams::default();
        let mut e = EgoState::new(Pose::new(0.0, 0.0, 0.0), 0.0);
        for _ in 0..10 {
            e.step(Action::new(0.0, 1.0), &p, 0.1, 100.0);
        }
        assert!((e.speed - 2.5).abs() < 1e-9);
        assert!((e.pose.pos.x - 1.25).abs() < 1e-9, "x = {}", e.pose.pos.x);
        for _ in 0..20 {
            e.step(Action::new(0.0, -1.0), &p, 0.1, 100.0);
        }
        assert_eq!(e.speed, 0.0);
        let mut f = EgoState::new(Pose::new(0.0, 0.0, 0.0), 9.0);
        f.step(Action::new(0.0, 1.0), &p, 0.1, 9.1);
        assert!((f.speed - 9.1).abs() < 1e-12);
    }

    #[test]
    fn full_left_turns_at_bicycle_yaw_rate() {
        let p = VehicleParams::default();
        let mut e = EgoState::new(Pose::new(0.0, 0.0, 0.0), 5.0);
        e.step(Action::new(1.0, 0.0), &p, 0.1, 100.0);
        let beta = libm::atan(p.lr * libm::tan(0.35) / p.wheelbase());
        let expect = 5.0 * libm::cos(beta) * libm::tan(0.35) / p.wheelbase();
        assert!((e.yaw_rate - expect).abs() < 1e-12 && e.yaw_rate > 0.0);
        assert!((e.accel_lat - 5.0 * expect).abs() < 1e-12);
    }
}
