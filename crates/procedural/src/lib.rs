//! Procedural hairstyles, the built-in default data of hairtool.
//!
//! Strands start on the scalp, leave it along the surface normal bent towards a combing
//! direction, then grow step by step under gravity (stiff near the root, softer towards the
//! tip) while a collider keeps them a small, per-strand distance outside the bust: hair drapes
//! over the head and falls on the shoulders. Styles differ by length, by the attractor they
//! grow towards (ponytails gather at a tie point behind or beside the head) and by a
//! displacement added along the grown path (waves, helical curls shared by a clump of
//! neighbouring strands). A last pass pushes every point out of the bust again.

pub mod collider;
pub mod grow;

pub use collider::{collider_for, roots_from_points, AnalyticCollider, Collider, ColliderError, GridCollider};
pub use grow::{generate, GenerateParams, Style};
