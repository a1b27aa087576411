//! Every struct the host shares with WGSL. Each is `#[repr(C)]` + `Pod`, made of u32, f32,
//! `[f32; 4]` and `[u32; 4]` only (vec3 is avoided: its 16-byte alignment inside structs is easy
//! to get wrong),
//! padded explicitly, and named like its twin in `shaders/shared/types.wgsl`.
//! `tests/gpu_layout.rs` checks sizes and offsets against naga's reflection of the WGSL.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use crate::camera::CameraFrame;
use crate::grid::{HashedCells, Lattice};
use crate::light_buffer::LightFrame;
use crate::render::RenderSettings;
use crate::scene::{Glossy, Light, LightKind, Material, MaterialTextures, Specular, Texture};
use crate::two_level::SubGrid;

fn vec4(v: Vec3, w: f32) -> [f32; 4] {
    [v.x, v.y, v.z, w]
}

/// `GpuPixel::truncated` bit that marks a pixel a refinement pass leaves alone (WGSL
/// `SKIP_PIXEL`); the driver's truncation flags use the low bits.
pub const SKIP_PIXEL: u32 = 0x8000_0000;

/// WGSL twin: `GridUniform`. Grid box, resolution, walk cap, light count and where every array
/// lies in the scene heap (and the hash table's shape for hashed cells).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GridUniform {
    pub bounds_min: [f32; 4],
    pub bounds_max: [f32; 4],
    pub cell_size: [f32; 4],
    pub inv_cell_size: [f32; 4],
    pub nx: u32,
    pub ny: u32,
    pub nz: u32,
    pub max_steps: u32,
    pub light_count: u32,
    pub light_samples: u32,
    pub cell_start_base: u32,
    pub prim_ids_base: u32,
    pub triangles_base: u32,
    pub normals_base: u32,
    pub triangle_materials_base: u32,
    pub materials_base: u32,
    pub lights_base: u32,
    pub hash_slots_base: u32,
    pub hash_mask: u32,
    pub hash_max_probe: u32,
    pub lb_resolution: u32,
    pub lb_cell_start_base: u32,
    pub lb_prim_ids_base: u32,
    pub lb_keys_base: u32,
    pub lb_frames_base: u32,
    pub positions_base: u32,
    pub area_count: u32,
    pub area_ids_base: u32,
    pub area_power_base: u32,
    pub area_areas_base: u32,
    pub texcoords_base: u32,
    pub textures_base: u32,
    pub texel_table_base: u32,
    /// Most secondary rays per camera sample (`GpuOptions::max_depth`; read with HAS_RAY_TREE).
    pub max_depth: u32,
    /// The two-level grid's [`GpuSubGrid`] records, one per top cell (read with TWO_LEVEL).
    pub sub_grids_base: u32,
    /// Most diffuse bounces per camera sample (`GpuOptions::bounces`; read with HAS_RAY_TREE).
    pub max_bounces: u32,
    /// Glossy continuations at a path's first glossy hit (`GpuOptions::glossy_samples`; read
    /// with HAS_GLOSSY).
    pub glossy_samples: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Where each scene array starts in the GPU's scene heap, in u32 words.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[allow(missing_docs)]
pub struct HeapBases {
    pub cell_start: u32,
    pub prim_ids: u32,
    pub triangles: u32,
    pub normals: u32,
    pub triangle_materials: u32,
    pub materials: u32,
    pub lights: u32,
    pub hash_slots: u32,
    pub lb_cell_start: u32,
    pub lb_prim_ids: u32,
    pub lb_keys: u32,
    pub lb_frames: u32,
    pub positions: u32,
    pub area_ids: u32,
    pub area_power: u32,
    pub area_areas: u32,
    pub texcoords: u32,
    pub textures: u32,
    pub texel_table: u32,
    pub sub_grids: u32,
}

impl GridUniform {
    /// From the lattice a structure's walk starts on (the uniform grid's, or the two-level
    /// grid's top), its hash table if its cells are hashed, the number of lights the scene has
    /// and where the arrays lie in the heap.
    pub fn new(
        lattice: &Lattice,
        hashed: Option<&HashedCells>,
        light_count: u32,
        bases: HeapBases,
        lb_resolution: u32,
        area: (u32, u32),
    ) -> GridUniform {
        let [nx, ny, nz] = lattice.dims;
        GridUniform {
            bounds_min: vec4(lattice.bounds.min, 0.0),
            bounds_max: vec4(lattice.bounds.max, 0.0),
            cell_size: vec4(lattice.cell_size, 0.0),
            inv_cell_size: vec4(lattice.inv_cell_size, 0.0),
            nx,
            ny,
            nz,
            max_steps: nx + ny + nz + 3,
            light_count,
            light_samples: area.1,
            cell_start_base: bases.cell_start,
            prim_ids_base: bases.prim_ids,
            triangles_base: bases.triangles,
            normals_base: bases.normals,
            triangle_materials_base: bases.triangle_materials,
            materials_base: bases.materials,
            lights_base: bases.lights,
            hash_slots_base: bases.hash_slots,
            hash_mask: hashed.map_or(0, |h| h.slots.len() as u32 - 1),
            hash_max_probe: hashed.map_or(0, |h| h.max_probe),
            lb_resolution,
            lb_cell_start_base: bases.lb_cell_start,
            lb_prim_ids_base: bases.lb_prim_ids,
            lb_keys_base: bases.lb_keys,
            lb_frames_base: bases.lb_frames,
            positions_base: bases.positions,
            area_count: area.0,
            area_ids_base: bases.area_ids,
            area_power_base: bases.area_power,
            area_areas_base: bases.area_areas,
            texcoords_base: bases.texcoords,
            textures_base: bases.textures,
            texel_table_base: bases.texel_table,
            max_depth: 0,
            sub_grids_base: bases.sub_grids,
            max_bounces: 0,
            glossy_samples: 0,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        }
    }
}

/// WGSL twin: `CameraUniform`. The camera frame plus the sampling parameters of one render.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct CameraUniform {
    pub eye: [f32; 4],
    pub forward: [f32; 4],
    pub right: [f32; 4],
    pub up: [f32; 4],
    pub scale_x: f32,
    pub scale_y: f32,
    pub width_f: f32,
    pub height_f: f32,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub want_centre: u32,
    pub cols: u32,
    pub rows: u32,
    pub seed_lo: u32,
    pub seed_hi: u32,
    /// Half the thin lens's aperture; 0 for the pinhole.
    pub lens_radius: f32,
    pub focus_distance: f32,
    /// The seed salted with `render::LENS_SALT`, for the lens samples' hashes.
    pub lens_seed_lo: u32,
    pub lens_seed_hi: u32,
}

impl CameraUniform {
    /// From a camera frame and the render settings (size, spp, seed, AOVs).
    pub fn new(frame: &CameraFrame, settings: &RenderSettings) -> CameraUniform {
        // The strata grid exactly as render::sample_offset computes it.
        let cols = (settings.spp as f32).sqrt().ceil() as u32;
        CameraUniform {
            eye: vec4(frame.eye, 0.0),
            forward: vec4(frame.forward, 0.0),
            right: vec4(frame.right, 0.0),
            up: vec4(frame.up, 0.0),
            scale_x: frame.scale_x,
            scale_y: frame.scale_y,
            width_f: frame.width as f32,
            height_f: frame.height as f32,
            width: frame.width,
            height: frame.height,
            spp: settings.spp,
            want_centre: (settings.spp == 1 || settings.aovs.any()) as u32,
            cols,
            rows: settings.spp.div_ceil(cols),
            seed_lo: settings.seed as u32,
            seed_hi: (settings.seed >> 32) as u32,
            lens_radius: frame.lens.map_or(0.0, |l| 0.5 * l.aperture),
            focus_distance: frame.lens.map_or(0.0, |l| l.focus_distance),
            lens_seed_lo: (settings.seed ^ crate::render::LENS_SALT) as u32,
            lens_seed_hi: ((settings.seed ^ crate::render::LENS_SALT) >> 32) as u32,
        }
    }
}

/// Sample number of the centre ray (WGSL `CENTRE`).
pub const CENTRE_SAMPLE: u32 = u32::MAX;

/// WGSL twin: `BandUniform`. The rows of the image one render's dispatches cover, the loop
/// iterations each invocation may run per advance dispatch, the camera samples per pixel, and
/// `first` (1: start from cleared pixels; 0: from the uploaded ones).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct BandUniform {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
    pub budget: u32,
    pub samples: u32,
    pub first: u32,
    pub _pad0: u32,
}

/// WGSL twin: `GpuRayState`. One pixel's resumable work between two advance dispatches (the
/// ray, its grid walk, the closest hit so far, the shading of the current sample; see
/// `shaders/shared/pixel.wgsl`). Device-only: the host never reads it, only sizes it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuRayState {
    pub origin: [f32; 4],
    pub dir: [f32; 4],
    pub next: [f32; 4],
    pub cell: [u32; 4],
    pub step: [u32; 4],
    pub visit: [u32; 4],
    pub best_t: f32,
    pub best_prim: u32,
    pub best_u: f32,
    pub best_v: f32,
    pub k: u32,
    pub last: u32,
    pub flags: u32,
    pub phase: u32,
    pub slot: u32,
    pub light: u32,
    pub lb_cell: u32,
    pub lb_bound: f32,
    pub lb_cached: u32,
    pub reaching: f32,
    pub possible: f32,
    pub weight: f32,
    pub p: [f32; 4],
    pub ng: [f32; 4],
    pub n: [f32; 4],
    pub base_color: [f32; 4],
    pub color: [f32; 4],
    pub contribution: [f32; 4],
    pub mailbox: [[u32; 4]; 4],
    pub outer_next: [f32; 4],
    pub outer_cell: [u32; 4],
    pub outer_step: [u32; 4],
    pub outer_visit: [u32; 4],
    pub outer_exit: [f32; 4],
}

/// One top cell of the two-level grid as `grid.wgsl` (`tl_sub_grid`) reads it: [`SubGrid`]
/// with the reciprocal cell size the CPU's walk uses ([`SubGrid::lattice`]), so both walk the
/// same numbers, and the words an empty-cell check needs first. Not a WGSL struct: the kernel
/// reads its five vec4s from the heap.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuSubGrid {
    /// Leaf cells per axis (x 0: no sub-grid), and the top cell's own triangle count.
    pub dims_big_count: [u32; 4],
    /// The sub-grid's lowest corner (f32 bits), and its first leaf cell in `cell_start`.
    pub min_first_cell: [u32; 4],
    /// One leaf cell's edge lengths (f32 bits), and where the own triangles start in `prim_ids`.
    pub cell_size_big_start: [u32; 4],
    /// The sub-grid's last planes (f32 bits); w unused.
    pub max: [u32; 4],
    /// The reciprocal cell size (f32 bits); w unused.
    pub inv_cell_size: [u32; 4],
}

impl From<&SubGrid> for GpuSubGrid {
    fn from(s: &SubGrid) -> GpuSubGrid {
        let bits = |v: Vec3, w: u32| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits(), w];
        let lattice = s.lattice();
        GpuSubGrid {
            dims_big_count: [s.nx, s.ny, s.nz, s.big_count],
            min_first_cell: bits(lattice.bounds.min, s.first_cell),
            cell_size_big_start: bits(lattice.cell_size, s.big_start),
            max: bits(lattice.bounds.max, 0),
            inv_cell_size: bits(lattice.inv_cell_size, 0),
        }
    }
}

/// WGSL twin: `GpuTriangle`. The three corners of one triangle (w unused), gathered by
/// primitive id so a test reads one contiguous 48 bytes instead of an index triple and then
/// three scattered positions; vec4 because an array of vec3 has a 16-byte stride anyway.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuTriangle {
    pub v0: [f32; 4],
    pub v1: [f32; 4],
    pub v2: [f32; 4],
}

impl GpuTriangle {
    /// From three corners (positions, or per-corner normals).
    pub fn new(c: [Vec3; 3]) -> GpuTriangle {
        GpuTriangle { v0: vec4(c[0], 0.0), v1: vec4(c[1], 0.0), v2: vec4(c[2], 0.0) }
    }
}

/// WGSL twin: `GpuMaterial`. The factors, and each texture's index into the heap's
/// `GpuTexture` array ([`NO_TEXTURE`]: none).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuMaterial {
    pub base_color: [f32; 4],
    pub emissive: [f32; 4],
    pub metallic: f32,
    pub roughness: f32,
    pub base_color_texture: u32,
    pub emissive_texture: u32,
    pub metallic_roughness_texture: u32,
    /// `TREE_*` bits: the material is smooth (a [`Specular`]), a thin wall, glossy (a
    /// [`Glossy`], whose factors `metallic` and `roughness` then are).
    pub tree_flags: u32,
    pub _pad1: u32,
    pub _pad2: u32,
    /// The ray tree's metallic, transmission and ior (`Specular`); w unused.
    pub specular: [f32; 4],
    /// The volume's absorption coefficient (`Specular::attenuation`); w unused.
    pub attenuation: [f32; 4],
}

/// [`GpuMaterial::tree_flags`]: the material is perfectly smooth (WGSL `TREE_SMOOTH`).
pub const TREE_SMOOTH: u32 = 1;
/// [`GpuMaterial::tree_flags`]: a thin wall (WGSL `TREE_THIN`).
pub const TREE_THIN: u32 = 2;
/// [`GpuMaterial::tree_flags`]: the material is glossy (WGSL `TREE_GLOSSY`).
pub const TREE_GLOSSY: u32 = 4;

/// "No texture" in a [`GpuMaterial`] (WGSL `NO_TEXTURE`).
pub const NO_TEXTURE: u32 = u32::MAX;

impl GpuMaterial {
    /// A material, its textures (`None` in a scene without textures), its ray-tree part and
    /// its glossy part.
    pub fn new(
        m: &Material,
        textures: Option<&MaterialTextures>,
        specular: Option<&Specular>,
        glossy: Option<&Glossy>,
    ) -> GpuMaterial {
        let mut t = textures.copied().unwrap_or_default();
        let mut tree_flags = specular.map_or(0, |s| TREE_SMOOTH | if s.thin { TREE_THIN } else { 0 });
        if let Some(g) = glossy {
            t.metallic_roughness_factor = [g.metallic, g.roughness];
            tree_flags |= TREE_GLOSSY;
        }
        let (specular, attenuation) = specular
            .map_or(([0.0; 4], [0.0; 4]), |s| ([s.metallic, s.transmission, s.ior, 0.0], vec4(s.attenuation, 0.0)));
        let index = |i: Option<u32>| i.unwrap_or(NO_TEXTURE);
        GpuMaterial {
            base_color: vec4(m.base_color, 1.0),
            emissive: vec4(m.emissive, 0.0),
            metallic: t.metallic_roughness_factor[0],
            roughness: t.metallic_roughness_factor[1],
            base_color_texture: index(t.base_color),
            emissive_texture: index(t.emissive),
            metallic_roughness_texture: index(t.metallic_roughness),
            tree_flags,
            _pad1: 0,
            _pad2: 0,
            specular,
            attenuation,
        }
    }
}

/// WGSL twin: `GpuTexture`. One texture: where its image's packed RGBA8 texels start in the
/// heap, the image's size, the sampler's wrap modes (`Wrap::code`), and the slot's
/// `KHR_texture_transform` (`transformed` 1: the rows of `UvTransform::m`, w unused).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuTexture {
    pub texels_base: u32,
    pub width: u32,
    pub height: u32,
    pub wrap_s: u32,
    pub wrap_t: u32,
    pub transformed: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub transform_u: [f32; 4],
    pub transform_v: [f32; 4],
}

impl GpuTexture {
    /// A texture whose image has `width` x `height` texels from heap word `texels_base` on.
    pub fn new(t: &Texture, texels_base: u32, width: u32, height: u32) -> GpuTexture {
        let m = t.transform.map_or([1.0, 0.0, 0.0, 0.0, 1.0, 0.0], |t| t.m);
        GpuTexture {
            texels_base,
            width,
            height,
            wrap_s: t.wrap_s.code(),
            wrap_t: t.wrap_t.code(),
            transformed: t.transform.is_some() as u32,
            _pad0: 0,
            _pad1: 0,
            transform_u: [m[0], m[1], m[2], 0.0],
            transform_v: [m[3], m[4], m[5], 0.0],
        }
    }
}

/// Light kinds as WGSL numbers them.
pub mod light_kind {
    /// Point light.
    pub const POINT: u32 = 0;
    /// Spot light.
    pub const SPOT: u32 = 1;
    /// Directional light.
    pub const DIRECTIONAL: u32 = 2;
}

/// WGSL twin: `GpuLight`. Host-side products (`color * intensity`, the spot cone's scale and
/// offset) are computed here with the same f32 operations the CPU tracer uses per shading point.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuLight {
    /// xyz position, w range (0: unlimited).
    pub position: [f32; 4],
    pub direction: [f32; 4],
    pub radiant: [f32; 4],
    pub kind: u32,
    pub spot_scale: f32,
    pub spot_offset: f32,
    pub _pad0: u32,
}

/// WGSL twin: `GpuLightFrame`. How one light maps a shadow-ray origin to its light-buffer cell
/// (`LightFrame`): a cube around `origin` (kind 0), or a parallel grid (kind 1) with `origin` the
/// unit vector towards the light, axes `e1`, `e2` (their w: the grid's minimum coordinates) and
/// `scale` cells per unit. `base`: the light's first cell.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuLightFrame {
    pub origin: [f32; 4],
    pub e1: [f32; 4],
    pub e2: [f32; 4],
    pub kind: u32,
    pub base: u32,
    pub scale0: f32,
    pub scale1: f32,
}

impl GpuLightFrame {
    /// The GPU form of one light's frame and first cell.
    pub fn new(frame: &LightFrame, base: u32) -> GpuLightFrame {
        match *frame {
            LightFrame::Cube { position } => GpuLightFrame {
                origin: vec4(position, 0.0),
                e1: [0.0; 4],
                e2: [0.0; 4],
                kind: 0,
                base,
                scale0: 0.0,
                scale1: 0.0,
            },
            LightFrame::Parallel { to_light, e1, e2, min, scale } => GpuLightFrame {
                origin: vec4(to_light, 0.0),
                e1: vec4(e1, min[0]),
                e2: vec4(e2, min[1]),
                kind: 1,
                base,
                scale0: scale[0],
                scale1: scale[1],
            },
        }
    }
}

impl From<&Light> for GpuLight {
    fn from(l: &Light) -> GpuLight {
        let (kind, spot_scale, spot_offset) = match l.kind {
            LightKind::Point => (light_kind::POINT, 0.0, 0.0),
            LightKind::Directional => (light_kind::DIRECTIONAL, 0.0, 0.0),
            LightKind::Spot { inner_cone, outer_cone } => {
                let cos_outer = outer_cone.cos();
                let scale = 1.0 / (inner_cone.cos() - cos_outer).max(0.001);
                (light_kind::SPOT, scale, -cos_outer * scale)
            }
        };
        GpuLight {
            position: vec4(l.position, l.range.filter(|r| *r > 0.0).unwrap_or(0.0)),
            direction: vec4(l.direction, 0.0),
            radiant: vec4(l.color * l.intensity, 0.0),
            kind,
            spot_scale,
            spot_offset,
            _pad0: 0,
        }
    }
}

/// WGSL twin: `GpuPixel`. Color (rgb; the sum of the samples when spp > 1) and visibility (a),
/// depth (`f32::MAX` on a miss), primitive id (`u32::MAX` on a miss), this pixel's work
/// counters, and `truncated` (non-zero when the driver cut a loop short).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct GpuPixel {
    pub color: [f32; 4],
    pub depth: f32,
    pub prim: u32,
    pub primary_rays: u32,
    pub primary_cells: u32,
    pub primary_tests: u32,
    pub shadow_rays: u32,
    pub shadow_cells: u32,
    pub shadow_tests: u32,
    pub primary_non_finite: u32,
    pub shadow_non_finite: u32,
    pub truncated: u32,
    pub primary_mailbox_skips: u32,
    pub shadow_mailbox_skips: u32,
    pub light_buffer_empty: u32,
    pub light_buffer_cache_hits: u32,
    /// The ray tree's reflection rays, their cells and tests; then its refraction rays'.
    pub reflection_rays: u32,
    pub reflection_cells: u32,
    pub reflection_tests: u32,
    pub refraction_rays: u32,
    pub refraction_cells: u32,
    pub refraction_tests: u32,
    /// The diffuse bounces' rays (indirect light), their cells and tests.
    pub indirect_rays: u32,
    pub indirect_cells: u32,
    pub indirect_tests: u32,
    /// The glossy rays, their cells and tests.
    pub glossy_rays: u32,
    pub glossy_cells: u32,
    pub glossy_tests: u32,
    pub _pad0: u32,
}

/// One shared struct as Rust lays it out: (WGSL name, size, [(member, offset)]).
pub type StructLayout = (&'static str, usize, Vec<(&'static str, usize)>);

/// Every shared struct, for the layout test against naga's reflection.
pub fn reflection() -> Vec<StructLayout> {
    macro_rules! describe {
        ($t:ident { $($f:ident),* $(,)? }) => {
            (stringify!($t), std::mem::size_of::<$t>(), vec![$((stringify!($f), std::mem::offset_of!($t, $f))),*])
        };
    }
    vec![
        describe!(GridUniform {
            bounds_min,
            bounds_max,
            cell_size,
            inv_cell_size,
            nx,
            ny,
            nz,
            max_steps,
            light_count,
            light_samples,
            cell_start_base,
            prim_ids_base,
            triangles_base,
            normals_base,
            triangle_materials_base,
            materials_base,
            lights_base,
            hash_slots_base,
            hash_mask,
            hash_max_probe,
            lb_resolution,
            lb_cell_start_base,
            lb_prim_ids_base,
            lb_keys_base,
            lb_frames_base,
            positions_base,
            area_count,
            area_ids_base,
            area_power_base,
            area_areas_base,
            texcoords_base,
            textures_base,
            texel_table_base,
            max_depth,
            sub_grids_base,
            max_bounces,
            glossy_samples,
            _pad0,
            _pad1,
            _pad2
        }),
        describe!(CameraUniform {
            eye,
            forward,
            right,
            up,
            scale_x,
            scale_y,
            width_f,
            height_f,
            width,
            height,
            spp,
            want_centre,
            cols,
            rows,
            seed_lo,
            seed_hi,
            lens_radius,
            focus_distance,
            lens_seed_lo,
            lens_seed_hi
        }),
        describe!(BandUniform { x0, y0, width, height, budget, samples, first, _pad0 }),
        describe!(GpuTriangle { v0, v1, v2 }),
        describe!(GpuMaterial {
            base_color,
            emissive,
            metallic,
            roughness,
            base_color_texture,
            emissive_texture,
            metallic_roughness_texture,
            tree_flags,
            _pad1,
            _pad2,
            specular,
            attenuation
        }),
        describe!(GpuTexture {
            texels_base,
            width,
            height,
            wrap_s,
            wrap_t,
            transformed,
            _pad0,
            _pad1,
            transform_u,
            transform_v
        }),
        describe!(GpuLight { position, direction, radiant, kind, spot_scale, spot_offset, _pad0 }),
        describe!(GpuLightFrame { origin, e1, e2, kind, base, scale0, scale1 }),
        describe!(GpuPixel {
            color,
            depth,
            prim,
            primary_rays,
            primary_cells,
            primary_tests,
            shadow_rays,
            shadow_cells,
            shadow_tests,
            primary_non_finite,
            shadow_non_finite,
            truncated,
            primary_mailbox_skips,
            shadow_mailbox_skips,
            light_buffer_empty,
            light_buffer_cache_hits,
            reflection_rays,
            reflection_cells,
            reflection_tests,
            refraction_rays,
            refraction_cells,
            refraction_tests,
            indirect_rays,
            indirect_cells,
            indirect_tests,
            glossy_rays,
            glossy_cells,
            glossy_tests,
            _pad0
        }),
        describe!(GpuRayState {
            origin,
            dir,
            next,
            cell,
            step,
            visit,
            best_t,
            best_prim,
            best_u,
            best_v,
            k,
            last,
            flags,
            phase,
            slot,
            light,
            lb_cell,
            lb_bound,
            lb_cached,
            reaching,
            possible,
            weight,
            p,
            ng,
            n,
            base_color,
            color,
            contribution,
            mailbox,
            outer_next,
            outer_cell,
            outer_step,
            outer_visit,
            outer_exit
        }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::AovSet;

    #[test]
    fn spot_light_constants_are_the_cpu_ones() {
        let light = Light {
            kind: LightKind::Spot { inner_cone: 0.2, outer_cone: 0.4 },
            position: Vec3::new(1.0, 2.0, 3.0),
            direction: -Vec3::Y,
            color: Vec3::new(1.0, 0.5, 0.25),
            intensity: 4.0,
            range: Some(7.0),
        };
        let g = GpuLight::from(&light);
        let scale = 1.0 / (0.2f32.cos() - 0.4f32.cos()).max(0.001);
        assert_eq!((g.kind, g.spot_scale, g.spot_offset), (light_kind::SPOT, scale, -0.4f32.cos() * scale));
        assert_eq!((g.position, g.radiant), ([1.0, 2.0, 3.0, 7.0], [4.0, 2.0, 1.0, 0.0]));
        let unlimited = GpuLight::from(&Light { range: Some(0.0), kind: LightKind::Directional, ..light });
        assert_eq!((unlimited.kind, unlimited.position[3]), (light_kind::DIRECTIONAL, 0.0));
    }

    #[test]
    fn camera_uniform_carries_the_sampling_grid_and_seed() {
        let cam = crate::camera::Camera { eye: Vec3::ZERO, target: -Vec3::Z, up: Vec3::Y, yfov: 1.0 };
        let frame = cam.frame(30, 20).unwrap();
        let settings = RenderSettings {
            width: 30,
            height: 20,
            spp: 10,
            seed: 0x1_0000_0002,
            aovs: AovSet::default(),
            region: None,
        };
        let u = CameraUniform::new(&frame, &settings);
        assert_eq!((u.cols, u.rows, u.seed_lo, u.seed_hi, u.want_centre), (4, 3, 2, 1, 0));
        assert_eq!((u.width_f, u.height_f, u.scale_x), (30.0, 20.0, frame.scale_x));
        let with_aovs = RenderSettings { aovs: AovSet { depth: true, ..AovSet::default() }, ..settings };
        assert_eq!(CameraUniform::new(&frame, &with_aovs).want_centre, 1);
    }
}
