//! The WGSL sources, joined in one fixed order: shared declarations first, then the helpers
//! each later file uses, then the kernel. Files are concatenated whole (no string surgery), so
//! a line in a naga error maps back to one file through [`locate`].

/// One WGSL file: its path under `shaders/` and its text.
#[derive(Clone, Copy, Debug)]
pub struct ShaderFile {
    /// Path relative to the crate's `shaders/` folder.
    pub path: &'static str,
    /// The file's text.
    pub source: &'static str,
}

macro_rules! shader_file {
    ($path:literal) => {
        ShaderFile { path: $path, source: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $path)) }
    };
}

/// The files every kernel starts with, in dependency order.
pub const SHARED_FILES: &[ShaderFile] = &[
    shader_file!("shared/types.wgsl"),
    shader_file!("shared/scene.wgsl"),
    shader_file!("shared/texture.wgsl"),
    shader_file!("shared/intersect.wgsl"),
    shader_file!("shared/camera.wgsl"),
    shader_file!("shared/walk.wgsl"),
    shader_file!("shared/grid.wgsl"),
    shader_file!("shared/packet.wgsl"),
    shader_file!("shared/light_buffer.wgsl"),
    shader_file!("shared/area_lights.wgsl"),
    shader_file!("shared/ray_tree.wgsl"),
    shader_file!("shared/shading.wgsl"),
    shader_file!("shared/pixel.wgsl"),
];

/// The render kernels' own file (init and advance), after the shared ones.
pub const RENDER_KERNEL: &[ShaderFile] = &[shader_file!("render.wgsl")];

/// The embedding kernel for an Rgba16Float texture (linear radiance), after the shared files.
pub const TEXTURE_KERNEL: &[ShaderFile] =
    &[shader_file!("texture_rgba16float.wgsl"), shader_file!("render_texture.wgsl")];

/// The embedding kernel for an Rgba8Unorm texture (sRGB-encoded), after the shared files.
pub const TEXTURE_RGBA8_KERNEL: &[ShaderFile] =
    &[shader_file!("texture_rgba8unorm.wgsl"), shader_file!("render_texture.wgsl")];

/// The walk-only test kernel's own file (`gpu::walk`), after types, intersect and walk.
pub const WALK_KERNEL: &[ShaderFile] = &[shader_file!("walk_debug.wgsl")];

/// The standalone kernel between two advance dispatches: the next one's size from the live count.
pub const BAND_ARGS_KERNEL: &[ShaderFile] = &[shader_file!("band_args.wgsl")];

/// Entry point of [`BAND_ARGS_KERNEL`].
pub const BAND_ARGS_ENTRY: &str = "band_args";

/// Entry point of the walk-only test kernel.
pub const WALK_ENTRY: &str = "walk_debug_main";

/// `shared/packet.wgsl`'s stand-in for a device without subgroup operations: no packets.
pub const PACKET_OFF: ShaderFile = shader_file!("shared/packet_off.wgsl");

/// All the files of one kernel: the shared ones, then its own.
pub fn kernel_files(kernel: &[ShaderFile]) -> Vec<ShaderFile> {
    [SHARED_FILES, kernel].concat()
}

/// [`kernel_files`] for a device with subgroup operations (`packets`), or, without them, with
/// [`PACKET_OFF`] in place of the packet walk.
pub fn kernel_files_for(kernel: &[ShaderFile], packets: bool) -> Vec<ShaderFile> {
    let mut files = kernel_files(kernel);
    if !packets {
        for f in &mut files {
            if f.path == "shared/packet.wgsl" {
                *f = PACKET_OFF;
            }
        }
    }
    files
}

/// Entry point of the embedding kernel.
pub const TEXTURE_ENTRY: &str = "render_texture_main";

/// Entry point of the render module's init kernel (every pixel of a band started).
pub const INIT_ENTRY: &str = "render_init";

/// Entry point of the render module's advance kernel (every live pixel advanced by a budget of
/// loop iterations); its `STAGE` override makes it the whole work or the timed trace or shade.
pub const ADVANCE_ENTRY: &str = "render_advance";

/// Pixels one workgroup covers (x, y); must match `@workgroup_size` in the kernels.
pub const WORKGROUP: (u32, u32) = (8, 8);

/// Every joined module the crate compiles, by name, for validation tests (`render_no_subgroups`:
/// the render kernel for a device without subgroup operations).
pub fn modules() -> Vec<(&'static str, String)> {
    vec![
        ("render", join(&kernel_files(RENDER_KERNEL))),
        ("render_no_subgroups", render_source(false)),
        ("render_texture", join(&kernel_files(TEXTURE_KERNEL))),
        ("render_texture_rgba8", join(&kernel_files(TEXTURE_RGBA8_KERNEL))),
        ("walk_debug", super::walk::walk_source()),
        ("band_args", join(BAND_ARGS_KERNEL)),
    ]
}

/// The render kernel's full source, with the packet walk where the device has subgroup
/// operations (`subgroups`).
pub fn render_source(subgroups: bool) -> String {
    join(&kernel_files_for(RENDER_KERNEL, subgroups))
}

/// The embedding kernel's full source for an output texture of `format` (Rgba16Float or
/// Rgba8Unorm), or None for any other format; `subgroups` as for [`render_source`].
pub fn texture_source(format: wgpu::TextureFormat, subgroups: bool) -> Option<String> {
    match format {
        wgpu::TextureFormat::Rgba16Float => Some(join(&kernel_files_for(TEXTURE_KERNEL, subgroups))),
        wgpu::TextureFormat::Rgba8Unorm => Some(join(&kernel_files_for(TEXTURE_RGBA8_KERNEL, subgroups))),
        _ => None,
    }
}

/// Environment variable naming a folder laid out like `shaders/`: where it holds a file, that
/// file's text replaces the built-in copy when the kernels are joined, so an edited kernel can be
/// measured without rebuilding the crate (docs/gpu.md). Unset, the built-in text is used.
/// [`locate`] keeps mapping lines by the built-in files.
pub const SHADER_DIR_VAR: &str = "GRIDTRACE_SHADER_DIR";

/// Concatenates `files`, each preceded by a comment naming it; see [`SHADER_DIR_VAR`].
pub fn join(files: &[ShaderFile]) -> String {
    join_from(files, std::env::var_os(SHADER_DIR_VAR).map(std::path::PathBuf::from).as_deref())
}

/// [`join`], with the files found under `dir` (if any) in place of the built-in ones.
pub fn join_from(files: &[ShaderFile], dir: Option<&std::path::Path>) -> String {
    let mut out = String::new();
    for f in files {
        let replaced = dir.and_then(|d| std::fs::read_to_string(d.join(f.path)).ok());
        let text = replaced.as_deref().unwrap_or(f.source);
        out.push_str("// ---- ");
        out.push_str(f.path);
        out.push_str(" ----\n");
        out.push_str(text);
        if !text.ends_with('\n') {
            out.push('\n');
        }
    }
    out
}

/// Maps a 1-based line of `join(files)` to (file path, 1-based line in that file).
pub fn locate(files: &[ShaderFile], line: usize) -> Option<(&'static str, usize)> {
    let mut start = 1;
    for f in files {
        // One header line, then the file's own lines.
        let lines = f.source.lines().count();
        if line > start && line <= start + lines {
            return Some((f.path, line - start));
        }
        start += lines + 1;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value of `const NAME: f32 = VALUE;` in a WGSL source.
    fn wgsl_f32_const(source: &str, name: &str) -> f32 {
        let decl = format!("const {name}: f32 = ");
        let line = source.lines().find(|l| l.starts_with(&decl)).unwrap_or_else(|| panic!("no {decl}"));
        line[decl.len()..].trim_end_matches(';').parse().unwrap()
    }

    #[test]
    fn walk_slack_constants_are_the_cpu_ones() {
        let walk = SHARED_FILES.iter().find(|f| f.path == "shared/walk.wgsl").unwrap().source;
        assert_eq!(wgsl_f32_const(walk, "CROSSING_SLACK"), crate::grid::CROSSING_SLACK);
        assert_eq!(wgsl_f32_const(walk, "CONFIRM_SLACK"), crate::grid::CONFIRM_SLACK);
        assert_eq!(wgsl_f32_const(walk, "NO_CONFIRM"), f32::MIN);
        let grid = SHARED_FILES.iter().find(|f| f.path == "shared/grid.wgsl").unwrap().source;
        assert_eq!(wgsl_f32_const(grid, "CONFIRM_REACH"), crate::grid::CONFIRM_REACH);
        let texture = SHARED_FILES.iter().find(|f| f.path == "shared/texture.wgsl").unwrap().source;
        assert_eq!(wgsl_f32_const(texture, "COORD_LIMIT"), crate::scene::texture::COORD_LIMIT);
    }

    #[test]
    fn a_shader_folder_replaces_only_the_files_it_holds() {
        let dir = std::env::temp_dir().join(format!("gridtrace-shader-dir-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("shared")).unwrap();
        std::fs::write(dir.join("shared/walk.wgsl"), "// an edited walk\n").unwrap();
        let files = kernel_files(RENDER_KERNEL);
        let joined = join_from(&files, Some(&dir));
        std::fs::remove_dir_all(&dir).unwrap();
        let walk = SHARED_FILES.iter().find(|f| f.path == "shared/walk.wgsl").unwrap().source;
        assert!(joined.contains("// ---- shared/walk.wgsl ----\n// an edited walk\n"));
        assert!(!joined.contains(walk));
        let unedited: Vec<ShaderFile> = files.iter().copied().filter(|f| f.path != "shared/walk.wgsl").collect();
        assert!(unedited.iter().all(|f| joined.contains(f.source)));
        assert_eq!(join_from(&files, None), join_from(&files, Some(std::path::Path::new("/nonexistent"))));
    }

    #[test]
    fn locate_maps_joined_lines_back_to_files() {
        let files = kernel_files(RENDER_KERNEL);
        let joined = join(&files);
        let lines: Vec<&str> = joined.lines().collect();
        for f in &files {
            let header = lines.iter().position(|l| *l == format!("// ---- {} ----", f.path)).unwrap() + 1;
            assert_eq!(locate(&files, header + 1), Some((f.path, 1)));
            assert_eq!(lines[header], f.source.lines().next().unwrap());
        }
    }
}
