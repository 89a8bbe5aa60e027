//! Standard environments used to check the learner (the driving world is rail-sim's).

pub mod pendulum;

pub use pendulum::Pendulum;
