//! Scene files: what a run simulates, read from RON.
//!
//! Owns the serde types of a scene ([`Scene`]), loading with errors that name the file, the line
//! and column, the field and the fix ([`SceneError`]), range checks of every value
//! ([`Scene::validate`]), and building a [`silt_coupling::Simulation`] from a scene
//! ([`Scene::build`]). With the CLI it is the only crate that reads files; see `ARCHITECTURE.md`.
//!
//! Units are SI throughout; `Option` fields mean "not set" and take the documented default.

#![warn(missing_docs)]

mod build;
mod error;
mod types;

pub use build::{Built, DerivedQuantities};
pub use error::{Invalid, SceneError};
pub use types::*;

use std::path::Path;

/// Reads, parses and validates a scene file.
pub fn load(path: &Path) -> Result<Scene, SceneError> {
    let source = std::fs::read_to_string(path).map_err(|e| SceneError::io(path, &e))?;
    parse(&source, path)
}

/// Parses and validates scene text; `path` is used in error messages only.
pub fn parse(source: &str, path: &Path) -> Result<Scene, SceneError> {
    // Newtype variants unwrap: `Newtonian(viscosity: 1.0e-3)` rather than `Newtonian((...))`.
    let scene: Scene = ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::UNWRAP_VARIANT_NEWTYPES)
        .from_str(source)
        .map_err(|e| SceneError::from_ron(path, source, &e))?;
    scene.validate().map_err(|problem| problem.locate(path, source))?;
    Ok(scene)
}
