//! Standard environments used to check the learners (the driving world is rail-sim's):
//! gymnasium's Pendulum-v1 and a constrained task with a known answer.

pub mod budget;
pub mod pendulum;

pub use budget::Budget;
pub use pendulum::Pendulum;
