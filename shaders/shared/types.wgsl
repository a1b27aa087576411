// Types and bindings shared by every gridtrace compute kernel. Each uniform/storage struct has
// a #[repr(C)] twin in src/gpu/layout.rs with the same name; tests/gpu_layout.rs checks that
// naga's layout of these structs matches the Rust one member by member.

// Stands in for "no plane crossing" and "no hit" without infinity (WGSL promises none).
const NEVER: f32 = 3.40282347e38;
// render::cpu::SHADOW_REACH: the fraction of the distance to a point light a shadow ray covers.
const SHADOW_REACH: f32 = 0.9999847412109375;
// GpuPixel.truncated bit the host sets on pixels a refinement pass must leave alone
// (layout::SKIP_PIXEL).
const SKIP_PIXEL: u32 = 0x80000000u;
// Primitive id of a miss.
const NO_PRIM: u32 = 0xffffffffu;
// Key of a free hash slot (grid::EMPTY_KEY).
const EMPTY_KEY: u32 = 0xffffffffu;
// Smallest normal f32: below it 1/x may overflow on the CPU and denormals are unspecified here.
const MIN_NORMAL: f32 = 1.17549435e-38;
const INV_PI: f32 = 0.31830987;
// std::f32::consts::PI.
const PI: f32 = 3.14159265358979;

// Twin: layout::GridUniform. Scene box, resolution, walk cap, lights and the heap layout.
struct GridUniform {
    bounds_min: vec4<f32>,
    bounds_max: vec4<f32>,
    cell_size: vec4<f32>,
    inv_cell_size: vec4<f32>,
    nx: u32,
    ny: u32,
    nz: u32,
    // nx + ny + nz + 3: more cells than any straight line can cross.
    max_steps: u32,
    light_count: u32,
    // Shadow rays per shaded point towards the area light (HAS_AREA_LIGHTS).
    light_samples: u32,
    // Where each array starts in the scene heap, in u32 words (multiples of 4).
    cell_start_base: u32,
    prim_ids_base: u32,
    triangles_base: u32,
    normals_base: u32,
    triangle_materials_base: u32,
    materials_base: u32,
    lights_base: u32,
    // Hashed cell storage (HASHED): table of (key, start, count) slots, power-of-two size.
    hash_slots_base: u32,
    hash_mask: u32,
    // Longest probe sequence of any stored key: bounds every lookup.
    hash_max_probe: u32,
    // Light buffer (LIGHT_BUFFER): cells per face edge, and where its arrays start.
    lb_resolution: u32,
    lb_cell_start_base: u32,
    lb_prim_ids_base: u32,
    lb_keys_base: u32,
    lb_frames_base: u32,
    // INDEXED_TRIANGLES: vertex positions (4 words each); triangles_base then holds index
    // triples (4 words each) instead of pre-gathered corners.
    positions_base: u32,
    // The area light (area_lights::AreaLights): emissive triangle ids, running power, areas.
    area_count: u32,
    area_ids_base: u32,
    area_power_base: u32,
    area_areas_base: u32,
    // Textures (HAS_TEXTURES): per-triangle texture coordinates (8 words each), the GpuTexture
    // array, and the 512-entry texel decode table (texture::decode_table).
    texcoords_base: u32,
    textures_base: u32,
    texel_table_base: u32,
    // Most secondary rays per camera sample (HAS_RAY_TREE).
    max_depth: u32,
    // TWO_LEVEL: one GpuSubGrid record (20 words) per top cell of the lattice above.
    sub_grids_base: u32,
    // Most diffuse bounces per camera sample (HAS_RAY_TREE).
    max_bounces: u32,
    // Glossy continuations at a path's first glossy hit (HAS_GLOSSY).
    glossy_samples: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Twin: layout::CameraUniform. CameraFrame plus the sampling parameters of one render.
struct CameraUniform {
    eye: vec4<f32>,
    forward: vec4<f32>,
    right: vec4<f32>,
    up: vec4<f32>,
    scale_x: f32,
    scale_y: f32,
    // Image size as f32, converted on the host exactly as CameraFrame::ray does.
    width_f: f32,
    height_f: f32,
    width: u32,
    height: u32,
    spp: u32,
    // 1 when the centre ray must be traced for the AOVs even though spp > 1.
    want_centre: u32,
    // Strata grid of sample_offset, computed on the host (sqrt/ceil are not exact everywhere).
    cols: u32,
    rows: u32,
    seed_lo: u32,
    seed_hi: u32,
    // The thin lens (CameraFrame::lens): half its aperture, 0 for the pinhole.
    lens_radius: f32,
    focus_distance: f32,
    // The seed salted with render::LENS_SALT.
    lens_seed_lo: u32,
    lens_seed_hi: u32,
}

// Sample number of the centre ray (the AOVs, and the color when spp is 1).
const CENTRE: u32 = 0xffffffffu;

// Twin: layout::BandUniform. The rows of the image one render's dispatches cover (the whole
// image when its pixels' state fits one binding) and what each advance dispatch may spend.
struct BandUniform {
    x0: u32,
    y0: u32,
    width: u32,
    height: u32,
    // Loop iterations one invocation may run in one advance dispatch, all loops together: far
    // below llvmpipe's 65535 per invocation (see pixel.wgsl), whatever the scene.
    budget: u32,
    // Camera samples per pixel: the centre ray (camera.want_centre), then spp jittered samples
    // when spp > 1.
    samples: u32,
    // 1: every pixel starts cleared; 0: from what the host uploaded (adaptive refinement).
    first: u32,
    _pad0: u32,
}
// Twin: layout::GpuTriangle. Corners pre-gathered by primitive id (w unused).
struct GpuTriangle {
    v0: vec4<f32>,
    v1: vec4<f32>,
    v2: vec4<f32>,
}

// Twin: layout::GpuMaterial. Factors, and each texture's GpuTexture index (NO_TEXTURE: none).
struct GpuMaterial {
    base_color: vec4<f32>,
    emissive: vec4<f32>,
    metallic: f32,
    roughness: f32,
    base_color_texture: u32,
    emissive_texture: u32,
    metallic_roughness_texture: u32,
    // TREE_* bits (ray_tree.wgsl): smooth, thin wall, glossy (metallic and roughness are then
    // its factors).
    tree_flags: u32,
    _pad1: u32,
    _pad2: u32,
    // The ray tree's metallic, transmission and ior; w unused.
    specular: vec4<f32>,
    // A volume's absorption coefficient (xyz).
    attenuation: vec4<f32>,
}

// Twin: layout::GpuTexture. Where an image's packed RGBA8 texels start in the heap, its size,
// and the sampler's wrap modes (WRAP_* in texture.wgsl).
struct GpuTexture {
    texels_base: u32,
    width: u32,
    height: u32,
    wrap_s: u32,
    wrap_t: u32,
    // 1: KHR_texture_transform's rows (texture::UvTransform::m) in transform_u.xyz, transform_v.xyz.
    transformed: u32,
    _pad0: u32,
    _pad1: u32,
    transform_u: vec4<f32>,
    transform_v: vec4<f32>,
}

// Twin: layout::GpuLightFrame. One light's light_buffer::LightFrame: kind 0 a direction cube
// around origin.xyz; kind 1 a parallel grid, origin.xyz the unit vector towards the light, axes
// e1.xyz and e2.xyz with the grid's minimum coordinates in their w, scale0/1 cells per unit.
struct GpuLightFrame {
    origin: vec4<f32>,
    e1: vec4<f32>,
    e2: vec4<f32>,
    kind: u32,
    // The light's first cell.
    base: u32,
    scale0: f32,
    scale1: f32,
}

// Twin: layout::GpuLight. Kind 0 point, 1 spot, 2 directional.
struct GpuLight {
    // xyz position; w range (0: none).
    position: vec4<f32>,
    // xyz unit travel direction.
    direction: vec4<f32>,
    // color * intensity, multiplied on the host like the CPU does.
    radiant: vec4<f32>,
    kind: u32,
    spot_scale: f32,
    spot_offset: f32,
    _pad0: u32,
}

// Twin: layout::GpuPixel. One pixel of output: color and AOVs plus per-pixel work counters
// (summed into u64 on the host).
struct GpuPixel {
    // rgb linear color, a visibility AOV.
    color: vec4<f32>,
    depth: f32,
    prim: u32,
    primary_rays: u32,
    primary_cells: u32,
    primary_tests: u32,
    shadow_rays: u32,
    shadow_cells: u32,
    shadow_tests: u32,
    primary_non_finite: u32,
    shadow_non_finite: u32,
    // Non-zero when a loop was cut short by the driver: the pixel is not to be trusted.
    truncated: u32,
    primary_mailbox_skips: u32,
    shadow_mailbox_skips: u32,
    // Shadow rays the light buffer answered from an empty cell, and by its cache.
    light_buffer_empty: u32,
    light_buffer_cache_hits: u32,
    // The ray tree's reflection rays, cells and tests, then its refraction rays'.
    reflection_rays: u32,
    reflection_cells: u32,
    reflection_tests: u32,
    refraction_rays: u32,
    refraction_cells: u32,
    refraction_tests: u32,
    // The diffuse bounces' rays (indirect light), cells and tests.
    indirect_rays: u32,
    indirect_cells: u32,
    indirect_tests: u32,
    // The glossy rays, cells and tests.
    glossy_rays: u32,
    glossy_cells: u32,
    glossy_tests: u32,
    _pad0: u32,
}

// One pixel's ray-tree path (ray_tree.wgsl): throughput and radiance so far, the next ray
// chosen at the hit being shaded. Kept between dispatches in the `states` binding (tree_slot).
// A camera sample's path through the ray tree (ray_tree.wgsl), kept in a GpuRayState slot.
struct GpuTreeState {
    throughput: vec4<f32>,
    radiance: vec4<f32>,
    next_dir: vec4<f32>,
    next_throughput: vec4<f32>,
    // Secondary rays traced, current kind | next kind << 8, current medium, next medium.
    info: vec4<u32>,
    // HAS_GLOSSY: where the path split at its first glossy hit (SPLIT_DONE | the continuation
    // being followed; 0 before), that hit (primitive, u and v bits), the ray that met it (xyz,
    // t in w), the path's throughput there, and its depth, bounces and medium there.
    split: vec4<u32>,
    split_dir: vec4<f32>,
    split_throughput: vec4<f32>,
    split_path: vec4<u32>,
}

// Twin: layout::GpuRayState. One pixel's work between two advance dispatches (pixel.wgsl):
// the ray being traced, its 3D-DDA state (GridWalk), the triangles of the visited cell still to
// test, the closest hit so far, and the shading of the current sample.
struct GpuRayState {
    // xyz: the ray's origin; w: its t_max.
    origin: vec4<f32>,
    // xyz: its unit direction; w: GridWalk.t_exit.
    dir: vec4<f32>,
    // xyz: GridWalk.next; w: GridWalk.confirm_below.
    next: vec4<f32>,
    // xyz: GridWalk.cell (i32 bits); w: GridWalk.pending.
    cell: vec4<u32>,
    // xyz: GridWalk.step (i32 bits); w: GridWalk.steps.
    step: vec4<u32>,
    // xyz: GridWalk.visit (i32 bits); w: GridWalk.axis.
    visit: vec4<u32>,
    // The closest hit so far (GridHit).
    best_t: f32,
    best_prim: u32,
    best_u: f32,
    best_v: f32,
    // The visited cell's triangles still to test: prim_ids[k..last].
    k: u32,
    last: u32,
    // STATE_* bits: walk alive, behind, hit found, shadow ray blocked, search going on.
    flags: u32,
    // PH_* (pixel.wgsl).
    phase: u32,
    // The camera sample being traced (0 .. band.samples), and the light (then area sample)
    // being shaded.
    slot: u32,
    light: u32,
    // A shadow ray's light-buffer cell, its key bound and the cell's cached occluder.
    lb_cell: u32,
    lb_bound: f32,
    lb_cached: u32,
    // Luminance of the lights that may reach the point, of those that do, and of the pending
    // shadow ray's contribution.
    reaching: f32,
    possible: f32,
    weight: f32,
    // The shaded point, its geometric and shading normals, its material's base color, the color
    // so far and the pending shadow ray's contribution (xyz; w unused).
    p: vec4<f32>,
    ng: vec4<f32>,
    n: vec4<f32>,
    base_color: vec4<f32>,
    color: vec4<f32>,
    contribution: vec4<f32>,
    // MAILBOX: the ray's mailbox (16 slots).
    mailbox: array<vec4<u32>, 4>,
    // TWO_LEVEL: the top-level walk paused while a sub-grid is walked (GridSearch.outer),
    // packed as the walk above: next and confirm_below, cell and pending, step and steps,
    // visit and axis, t_exit.
    outer_next: vec4<f32>,
    outer_cell: vec4<u32>,
    outer_step: vec4<u32>,
    outer_visit: vec4<u32>,
    outer_exit: vec4<f32>,
}

struct Ray {
    origin: vec3<f32>,
    dir: vec3<f32>,
    inv_dir: vec3<f32>,
    // Watertight-test frame: [kx, ky, kz] and the shear (geometry::shear_frame).
    axes: vec3<u32>,
    shear: vec3<f32>,
}

struct Counters {
    rays: u32,
    cells: u32,
    tests: u32,
    non_finite: u32,
    // 1 when a loop was cut short by the driver (see grid.wgsl).
    truncated: u32,
    // Triangle tests the ray's mailbox skipped (see grid.wgsl).
    mailbox_skips: u32,
    // Light-buffer answers from an empty cell, and from the on-demand cache (light_buffer.wgsl).
    light_buffer_empty: u32,
    light_buffer_cache_hits: u32,
}

// Overridable at pipeline creation: a scene without lights or normals pays for neither.
override HAS_LIGHTS: bool = true;
override HAS_NORMALS: bool = true;

// log2 of the words in one heap chunk, and how many chunks the scene uses (1 to 4).
override HEAP_SHIFT: u32 = 25u;
override HEAP_CHUNKS: u32 = 1u;
// Cells in a hash table of the non-empty ones (grid::HashedCells) instead of cell_start.
override HASHED: bool = false;
// A scene with emissive triangles lit as an area light (--light-samples > 0).
override HAS_AREA_LIGHTS: bool = false;
// A scene some of whose materials sample textures (texture.wgsl); off, no texture code runs.
override HAS_TEXTURES: bool = false;
// A scene with mirrors or glass and --max-depth above 0 (ray_tree.wgsl); off, no secondary ray.
override HAS_RAY_TREE: bool = false;
// A scene with glossy materials (the GGX BRDF in shading.wgsl, glossy rays in ray_tree.wgsl
// with HAS_RAY_TREE); off, none of it is compiled.
override HAS_GLOSSY: bool = false;
// The work counters of GpuPixel (rays, cells, tests, ...; GpuOptions::counters): off, they
// are never stored, so the compiler drops their arithmetic; `truncated` is kept either way.
override COUNTERS: bool = true;

@group(0) @binding(0) var<uniform> grid: GridUniform;
// The scene heap: every array (cell_start, prim_ids, triangles, normals, materials, lights)
// back to back, split into chunks that each fit one storage binding (lavapipe: 128 MiB), so a
// scene may be larger than a binding. Unused chunks are bound to a 16-byte dummy.
@group(0) @binding(1) var<storage, read> heap0: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> heap1: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> heap2: array<vec4<u32>>;
@group(0) @binding(4) var<storage, read> heap3: array<vec4<u32>>;
// The light buffer's on-demand cache (LightBuffer::last_occluder): one word per cell.
@group(0) @binding(5) var<storage, read_write> lb_last_occluder: array<atomic<u32>>;

@group(1) @binding(0) var<uniform> camera: CameraUniform;
@group(1) @binding(1) var<uniform> band: BandUniform;
@group(1) @binding(2) var<storage, read_write> pixels: array<GpuPixel>;
// One state per pixel of the band, carried from one advance dispatch to the next; with
// HAS_RAY_TREE, after them one more per pixel holding its ray-tree path (ray_tree.wgsl).
@group(1) @binding(3) var<storage, read_write> states: array<GpuRayState>;
// [0]: pixels still live after the last advance dispatch (band_args.wgsl reads and clears it).
@group(1) @binding(4) var<storage, read_write> control: array<atomic<u32>>;
