//! One error type for the library: every failure a user can cause names what went wrong and where.

use std::path::PathBuf;

/// Errors produced while loading scenes, building acceleration structures, rendering and writing images.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The scene file could not be read at all.
    #[error("cannot read scene {path}: {source}")]
    SceneRead {
        /// The file that was being read.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The file is not valid glTF 2.0 (malformed JSON, truncated GLB, failed validation).
    #[error("invalid glTF {path}: {message}")]
    GltfInvalid {
        /// The glTF file.
        path: PathBuf,
        /// What the parser or validator reported.
        message: String,
    },
    /// A buffer (`.bin` or data URI) referenced by the glTF could not be loaded.
    #[error("glTF {path}: cannot load buffer {index}: {message}")]
    GltfBuffer {
        /// The glTF file.
        path: PathBuf,
        /// Index of the buffer in the glTF `buffers` array.
        index: usize,
        /// What went wrong.
        message: String,
    },
    /// An image a texture uses could not be read or decoded (corrupt, truncated, not PNG/JPEG).
    #[error("glTF {path}: cannot load image {index}{name}: {message}")]
    GltfImage {
        /// The glTF file.
        path: PathBuf,
        /// Index of the image in the glTF `images` array.
        index: usize,
        /// ` (its uri or name)`, or empty.
        name: String,
        /// What went wrong.
        message: String,
    },
    /// The glTF requires an extension gridtrace does not implement.
    #[error("glTF {path} requires unsupported extension {name} (pass --ignore-extension {name} to load it anyway)")]
    UnsupportedExtension {
        /// The glTF file.
        path: PathBuf,
        /// The extension name.
        name: String,
    },
    /// A mesh holds data gridtrace cannot use (non-finite positions, out-of-range indices, missing positions).
    #[error("glTF {path}: mesh {mesh} ({mesh_name}) primitive {primitive}: {message}")]
    BadMesh {
        /// The glTF file.
        path: PathBuf,
        /// Mesh index.
        mesh: usize,
        /// Mesh name, or `unnamed`.
        mesh_name: String,
        /// Primitive index within the mesh.
        primitive: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A scene with no triangles to trace.
    #[error("scene {path} has no triangles to render")]
    EmptyScene {
        /// The scene file.
        path: PathBuf,
    },
    /// `--camera N` names a camera the scene does not have.
    #[error("camera {index} does not exist: the scene has {count} camera(s)")]
    NoSuchCamera {
        /// Requested camera index.
        index: usize,
        /// Number of cameras in the scene.
        count: usize,
    },
    /// An invalid render setting (resolution, samples, camera vectors, grid size).
    #[error("{0}")]
    InvalidSetting(String),
    /// An output file could not be written.
    #[error("cannot write {path}: {message}")]
    Output {
        /// The output path.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A feature that is not implemented in this build.
    #[error("{0}")]
    NotYet(String),
    /// The GPU path failed: no adapter, a device or shader error, a timeout waiting for the device.
    #[error("gpu: {0}")]
    Gpu(String),
}

/// Result alias used across the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;
