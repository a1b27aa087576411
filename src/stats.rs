//! The `--stats` report: the lecture's cost model of a render as measured. One JSON object
//! (for tools) with the grid's build facts, the time of each phase, and per ray kind the rays,
//! cells visited and triangle tests; or the same figures as a short table (`text_report`).

use serde::Serialize;

use crate::accel::{Accel, AccelKind};
use crate::grid::TraversalCounters;
use crate::render::RenderOutput;

/// Per-kind ray costs.
#[derive(Clone, Debug, Serialize)]
pub struct RayStats {
    /// Rays traced.
    pub rays: u64,
    /// Mean cells visited per ray, at every level.
    pub cells_per_ray: f64,
    /// Of those, mean top cells per ray (two-level grid; 0 for the uniform grid).
    pub top_cells_per_ray: f64,
    /// Mean ray/triangle tests per ray.
    pub tests_per_ray: f64,
    /// Rays with non-finite origin or direction (ended as misses).
    pub non_finite: u64,
    /// Mean triangle tests per ray the mailbox saved (0 with `--mailbox off`).
    pub mailbox_skips_per_ray: f64,
    /// Rays the light buffer answered from an empty cell, with no test (shadow rays only).
    pub light_buffer_empty: u64,
    /// Rays the light buffer's on-demand cache answered (shadow rays only).
    pub light_buffer_cache_hits: u64,
}

impl RayStats {
    fn of(c: &TraversalCounters) -> RayStats {
        let per = |x: u64| if c.rays == 0 { 0.0 } else { x as f64 / c.rays as f64 };
        RayStats {
            rays: c.rays,
            cells_per_ray: per(c.cells),
            top_cells_per_ray: per(c.top_cells),
            tests_per_ray: per(c.tests),
            non_finite: c.non_finite,
            mailbox_skips_per_ray: per(c.mailbox_skips),
            light_buffer_empty: c.light_buffer_empty,
            light_buffer_cache_hits: c.light_buffer_cache_hits,
        }
    }
}

/// The recursive ray tree's size, when the render followed it (mirrors or glass, and
/// `--max-depth` above 0).
#[derive(Clone, Debug, Serialize)]
pub struct RayTreeStats {
    /// Most secondary rays per camera sample.
    pub max_depth: u32,
    /// Glossy continuations at a path's first glossy hit (`--glossy-samples`).
    pub glossy_samples: u32,
    /// Reflection rays (mirror and total internal reflection).
    pub reflection: RayStats,
    /// Refraction rays (transmission into, out of or through a surface).
    pub refraction: RayStats,
    /// Diffuse bounces' rays (indirect light, `--bounces`).
    pub indirect: RayStats,
    /// Glossy rays (`--glossy-samples`).
    pub glossy: RayStats,
    /// Rays of every kind (primary, shadow, reflection, refraction, indirect, glossy) per
    /// pixel: the size of a pixel's ray tree, summed over its samples.
    pub rays_per_pixel: f64,
    /// Reflection, refraction, indirect and glossy rays per pixel.
    pub secondary_rays_per_pixel: f64,
}

impl RayTreeStats {
    /// From a finished render that followed the ray tree up to `max_depth`, with
    /// `glossy_samples`.
    pub fn new(out: &RenderOutput, max_depth: u32, glossy_samples: u32) -> RayTreeStats {
        let pixels = (out.width as u64 * out.height as u64).max(1) as f64;
        let secondary = out.reflection.rays + out.refraction.rays + out.indirect.rays + out.glossy.rays;
        RayTreeStats {
            max_depth,
            glossy_samples,
            reflection: RayStats::of(&out.reflection),
            refraction: RayStats::of(&out.refraction),
            indirect: RayStats::of(&out.indirect),
            glossy: RayStats::of(&out.glossy),
            rays_per_pixel: (out.primary.rays + out.shadow.rays + secondary) as f64 / pixels,
            secondary_rays_per_pixel: secondary as f64 / pixels,
        }
    }
}

/// The light buffer's size and build cost.
#[derive(Clone, Debug, Serialize)]
pub struct LightBufferStats {
    /// Cells per face edge actually used (after any reduction to fit).
    pub resolution: u32,
    /// Cells over all lights.
    pub cells: usize,
    /// Empty cells (shadow rays there need no test at all).
    pub empty_cells: usize,
    /// Triangle references over all cells.
    pub references: usize,
    /// Bytes of its arrays.
    pub bytes: u64,
    /// Build time.
    pub build_ms: f64,
}

impl LightBufferStats {
    /// Collects the figures of a built light buffer.
    pub fn new(b: &crate::light_buffer::LightBuffer) -> LightBufferStats {
        LightBufferStats {
            resolution: b.resolution,
            cells: b.cell_count(),
            empty_cells: b.cell_start.windows(2).filter(|w| w[0] == w[1]).count(),
            references: b.prim_ids.len(),
            bytes: b.memory_bytes(),
            build_ms: b.build_ms,
        }
    }
}

/// The textures a render looked up at its hits (`--stats` `textures`, absent without any).
#[derive(Clone, Debug, Serialize)]
pub struct TextureStats {
    /// glTF textures in use (an image and its wrap modes).
    pub textures: usize,
    /// Decoded images.
    pub images: usize,
    /// Texels over all images.
    pub texels: u64,
    /// Bytes of texels held (4 per texel; on the GPU, in the scene heap).
    pub bytes: u64,
    /// Materials with a base color, emissive or metallic-roughness texture.
    pub textured_materials: usize,
}

impl TextureStats {
    /// The figures of `scene`'s textures, or None when it has none.
    pub fn new(scene: &crate::scene::Scene) -> Option<TextureStats> {
        scene.has_textures().then(|| TextureStats {
            textures: scene.textures.len(),
            images: scene.images.len(),
            texels: scene.images.iter().map(|i| i.texels.len() as u64).sum(),
            bytes: scene.texel_bytes(),
            textured_materials: (scene.material_textures.iter())
                .filter(|t| t.base_color.is_some() || t.emissive.is_some() || t.metallic_roughness.is_some())
                .count(),
        })
    }
}

/// Everything `--stats` prints.
#[derive(Clone, Debug, Serialize)]
pub struct RenderStats {
    /// Which tracer ran (`cpu` or `gpu`).
    pub backend: String,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Samples per pixel.
    pub spp: u32,
    /// Lights in the scene (defaults included).
    pub lights: usize,
    /// Triangles in the scene.
    pub triangles: usize,
    /// Zero-area triangles left out of the grid.
    pub degenerate_triangles: usize,
    /// The acceleration structure (`--accel`).
    pub accel: AccelKind,
    /// Cells per axis (two-level: of the top grid).
    pub grid_dims: [u32; 3],
    /// Total cells (two-level: top and leaf cells).
    pub cells: u64,
    /// Cells with no triangle (two-level: empty top and leaf cells).
    pub empty_cells: u64,
    /// Triangle references stored (two-level: in the leaf cells).
    pub references: u64,
    /// References bounding-box insertion makes.
    pub references_bbox: u64,
    /// References exact insertion makes (when it was used).
    pub references_exact: Option<u64>,
    /// Insertion method.
    pub insertion: crate::grid::Insertion,
    /// Density lambda (absent when dims were explicit).
    pub grid_density: Option<f32>,
    /// Dense or hashed.
    pub grid_storage: crate::grid::Storage,
    /// Bytes of the structure in use (cell storage + `prim_ids`; two-level: with the sub-grid
    /// records).
    pub grid_bytes: u64,
    /// `grid_bytes` per triangle.
    pub bytes_per_triangle: f64,
    /// The two-level grid's own figures, when it was used.
    pub two_level: Option<crate::two_level::TwoLevelInfo>,
    /// Bytes the dense layout takes or would take (two-level: `grid_bytes`).
    pub grid_bytes_dense: u64,
    /// Bytes the hashed layout takes or would take (two-level: `grid_bytes`).
    pub grid_bytes_hashed: u64,
    /// Scene load time.
    pub load_ms: f64,
    /// Grid build time.
    pub build_ms: f64,
    /// Render time (tracing and shading).
    pub render_ms: f64,
    /// Camera rays.
    pub primary_rays: u64,
    /// Shadow rays.
    pub shadow_rays: u64,
    /// Millions of rays (all kinds) per second of render time.
    pub mrays_per_s: f64,
    /// Mean cells visited per ray, all kinds.
    pub mean_cells_per_ray: f64,
    /// Mean triangle tests per ray, all kinds.
    pub mean_tests_per_ray: f64,
    /// Whether the per-ray mailbox was on.
    pub mailbox: bool,
    /// The light buffer, when shadow rays used one.
    pub light_buffer: Option<LightBufferStats>,
    /// Camera-ray costs.
    pub primary: RayStats,
    /// Shadow-ray costs.
    pub shadow: RayStats,
    /// Pixels x samples per pixel: the camera rays the cost model starts from.
    pub pixels: u64,
    /// Time of each phase, in order.
    pub phases: Phases,
    /// World position of the scene's origin (non-zero when the loader recentred a far scene).
    pub world_origin: [f64; 3],
    /// What adaptive supersampling did, when it ran.
    pub adaptive: Option<crate::render::adaptive::AdaptiveReport>,
    /// Shadow rays per shaded point towards the area light (`--light-samples`).
    pub light_samples: u32,
    /// Emissive triangles sampled as the area light (0 when none or `--light-samples 0`).
    pub area_light_triangles: usize,
    /// The textures the render looked up, when the scene has any (and `--textures` is on).
    pub textures: Option<TextureStats>,
    /// The ray tree (reflection and refraction rays), when the render followed it.
    pub ray_tree: Option<RayTreeStats>,
    /// The optional cost factors this render paid for, of `textures`, `ray_tree`, `glossy`,
    /// `area_lights`, `light_buffer`, `adaptive`, `focal`, `indirect`, `animation` (posed at
    /// `--time`): what a scene or flag switched on beyond the
    /// plain direct lighting of untextured, rough surfaces (on the GPU: what the kernel was
    /// compiled with).
    pub factors: Vec<&'static str>,
}

/// Milliseconds per phase of a render, in the order they run. The render itself is split into
/// **trace** (primary rays: camera rays and their closest hit through the grid) and **shade**
/// (everything after the hit: shadow rays through the grid or the light buffer, area-light
/// samples, the shading arithmetic); see [`TraceShadeSplit`](crate::render::TraceShadeSplit).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Phases {
    /// Reading and flattening the glTF file.
    pub load_ms: f64,
    /// Building the grid.
    pub grid_build_ms: f64,
    /// Building the light buffer, when used.
    pub light_buffer_build_ms: Option<f64>,
    /// GPU only: packing and uploading the scene, compiling the kernel.
    pub upload_ms: Option<f64>,
    /// Wall time of the whole render (tracing and shading).
    pub render_ms: f64,
    /// Tracing primary rays. CPU: `render_ms` split in proportion to the thread time of the
    /// trace loops (so `trace_ms + shade_ms == render_ms`); GPU: the trace kernels' GPU time
    /// from timestamp queries. `None` when not measured (the f64 reference; a GPU adapter
    /// without timestamp queries).
    pub trace_ms: Option<f64>,
    /// Shading the hits, measured as `trace_ms` is.
    pub shade_ms: Option<f64>,
    /// CPU only: thread-milliseconds in the trace loops, summed over all threads.
    pub trace_thread_ms: Option<f64>,
    /// CPU only: thread-milliseconds in the shade loops, summed over all threads.
    pub shade_thread_ms: Option<f64>,
    /// CPU only: of `shade_ms`, the point-light shadow ray searches alone, split from
    /// `render_ms` as `trace_ms` is (`None` with the light buffer or area lights, whose shadow
    /// rays are not timed apart).
    pub shadow_search_ms: Option<f64>,
    /// CPU only: thread-milliseconds in those searches, summed over all threads.
    pub shadow_search_thread_ms: Option<f64>,
    /// GPU only: copying results back.
    pub readback_ms: Option<f64>,
    /// Writing the image and AOV files.
    pub write_ms: f64,
}

impl Phases {
    /// Sets the render's time and its trace/shade split (left `None` when unmeasured).
    pub fn set_render(&mut self, out: &RenderOutput) {
        self.render_ms = out.render_ms;
        let split = out.split.as_ref();
        self.trace_ms = split.map(|s| s.trace_ms);
        self.shade_ms = split.map(|s| s.shade_ms);
        self.trace_thread_ms = split.and_then(|s| s.trace_thread_ms);
        self.shade_thread_ms = split.and_then(|s| s.shade_thread_ms);
        self.shadow_search_ms = split.and_then(|s| s.shadow_search_ms);
        self.shadow_search_thread_ms = split.and_then(|s| s.shadow_search_thread_ms);
    }
}

impl RenderStats {
    /// Collects the report from the structure (a `&Grid`, a `&TwoLevelGrid` or an [`Accel`])
    /// and a finished render.
    pub fn new<'a>(
        backend: &str,
        accel: impl Into<Accel<'a>>,
        out: &RenderOutput,
        spp: u32,
        lights: usize,
        load_ms: f64,
        mailbox: bool,
    ) -> RenderStats {
        let accel = accel.into();
        let mut all = out.primary;
        all.add(&out.shadow);
        all.add(&out.reflection);
        all.add(&out.refraction);
        let total = RayStats::of(&all);
        let bytes = accel.memory_bytes();
        let mut stats = RenderStats {
            backend: backend.to_owned(),
            width: out.width,
            height: out.height,
            spp,
            lights,
            triangles: 0,
            degenerate_triangles: 0,
            accel: accel.kind(),
            grid_dims: [0; 3],
            cells: 0,
            empty_cells: 0,
            references: 0,
            references_bbox: 0,
            references_exact: None,
            insertion: crate::grid::Insertion::Bbox,
            grid_density: None,
            grid_storage: crate::grid::Storage::Dense,
            grid_bytes: bytes,
            bytes_per_triangle: 0.0,
            two_level: None,
            grid_bytes_dense: bytes,
            grid_bytes_hashed: bytes,
            load_ms,
            build_ms: accel.build_ms(),
            render_ms: out.render_ms,
            primary_rays: out.primary.rays,
            shadow_rays: out.shadow.rays,
            mrays_per_s: if out.render_ms > 0.0 { all.rays as f64 / (out.render_ms * 1e3) } else { 0.0 },
            mean_cells_per_ray: total.cells_per_ray,
            mean_tests_per_ray: total.tests_per_ray,
            mailbox,
            light_buffer: None,
            primary: RayStats::of(&out.primary),
            shadow: RayStats::of(&out.shadow),
            pixels: out.width as u64 * out.height as u64,
            phases: {
                let mut phases = Phases { load_ms, grid_build_ms: accel.build_ms(), ..Phases::default() };
                phases.set_render(out);
                phases
            },
            world_origin: [0.0; 3],
            adaptive: None,
            light_samples: 0,
            area_light_triangles: 0,
            textures: None,
            ray_tree: None,
            factors: Vec::new(),
        };
        match accel {
            Accel::Grid(grid) => {
                let info = &grid.info;
                stats.triangles = info.triangles;
                stats.degenerate_triangles = info.degenerate_triangles;
                stats.grid_dims = grid.dims;
                stats.cells = grid.cell_count();
                stats.empty_cells = info.empty_cells;
                stats.references = info.references;
                stats.references_bbox = info.references_bbox;
                stats.references_exact = info.references_exact;
                stats.insertion = info.insertion;
                stats.grid_density = info.density;
                stats.grid_storage = info.storage;
                stats.grid_bytes_dense = grid.dense_bytes();
                stats.grid_bytes_hashed = grid
                    .hashed
                    .as_ref()
                    .map_or(grid.hashed_bytes(), |h| h.memory_bytes() + 4 * grid.prim_ids.len() as u64);
            }
            Accel::TwoLevel(grid) => {
                let info = &grid.info;
                stats.triangles = info.triangles;
                stats.degenerate_triangles = info.degenerate_triangles;
                stats.grid_dims = info.top_dims;
                stats.cells = info.top_cells + info.leaf_cells;
                stats.empty_cells = info.empty_top_cells + info.empty_leaf_cells;
                stats.references = info.references;
                stats.references_bbox = info.references_bbox;
                stats.insertion = info.insertion;
                stats.two_level = Some(info.clone());
            }
        }
        stats.bytes_per_triangle = if stats.triangles == 0 { 0.0 } else { bytes as f64 / stats.triangles as f64 };
        stats
    }
}

/// The `--stats` figures as a short table for people (`--stats-format text`), read from the
/// JSON object so that both formats always show the same numbers.
pub fn text_report(v: &serde_json::Value) -> String {
    use std::fmt::Write;
    let num = |path: &[&str]| path.iter().fold(v, |v, k| &v[*k]).as_f64();
    let ms = |path: &[&str]| num(path).map_or("-".to_owned(), |x| format!("{x:.1} ms"));
    let text = |k: &str| v[k].as_str().unwrap_or("?").to_owned();
    let mut out = String::new();
    let (w, h, spp) = (num(&["width"]).unwrap_or(0.0), num(&["height"]).unwrap_or(0.0), num(&["spp"]).unwrap_or(1.0));
    let _ = writeln!(
        out,
        "{} render, {w}x{h} px x {spp} spp, {} triangles, {} light(s){}",
        text("backend"),
        num(&["triangles"]).unwrap_or(0.0),
        num(&["lights"]).unwrap_or(0.0),
        v["adapter"].as_str().map_or(String::new(), |a| format!(", adapter {a}")),
    );
    let dims: Vec<String> = v["grid_dims"].as_array().map_or(vec![], |d| d.iter().map(|x| x.to_string()).collect());
    let _ = writeln!(
        out,
        "{} {} ({}, {} insertion), {} references, {:.2} MiB; mailbox {}",
        if v["accel"].as_str() == Some("two-level") { "two-level grid, top" } else { "grid" },
        dims.join("x"),
        text("grid_storage"),
        text("insertion"),
        num(&["references"]).unwrap_or(0.0),
        num(&["grid_bytes"]).unwrap_or(0.0) / 1048576.0,
        if v["mailbox"].as_bool() == Some(true) { "on" } else { "off" },
    );
    if v["two_level"].is_object() {
        let t = |k: &str| num(&["two_level", k]).unwrap_or(0.0);
        let _ = writeln!(
            out,
            "two-level: top lambda {} ({} of {} top cells non-empty), leaf lambda {} ({} leaf cells, {} empty); \
             {:.1} bytes per triangle",
            t("top_density"),
            t("top_cells") - t("empty_top_cells"),
            t("top_cells"),
            t("leaf_density"),
            t("leaf_cells"),
            t("empty_leaf_cells"),
            num(&["bytes_per_triangle"]).unwrap_or(0.0),
        );
    }
    if v["light_buffer"].is_object() {
        let _ = writeln!(
            out,
            "light buffer R {}, {} references, {:.2} MiB; shadow rays answered by an empty cell {}, by the cache {}",
            num(&["light_buffer", "resolution"]).unwrap_or(0.0),
            num(&["light_buffer", "references"]).unwrap_or(0.0),
            num(&["light_buffer", "bytes"]).unwrap_or(0.0) / 1048576.0,
            num(&["shadow", "light_buffer_empty"]).unwrap_or(0.0),
            num(&["shadow", "light_buffer_cache_hits"]).unwrap_or(0.0),
        );
    }
    let phase = |p: &str| format!("{} {}", p.replace('_', " "), ms(&["phases", &format!("{p}_ms")]));
    let mut list: Vec<String> = ["load", "grid_build", "light_buffer_build", "upload"].map(phase).to_vec();
    list.push(format!("{} = {} + {}", phase("render"), phase("trace"), phase("shade")));
    list.extend(["readback", "write"].map(phase));
    let _ = writeln!(out, "phases: {}", list.join(" | "));
    match (num(&["phases", "trace_thread_ms"]), num(&["phases", "shade_thread_ms"]), num(&["phases", "trace_ms"])) {
        (Some(t), Some(s), _) => {
            let _ = writeln!(
                out,
                "trace/shade thread time: {t:.1} ms + {s:.1} ms summed over threads (render split in this proportion)"
            );
            if let Some(search) = num(&["phases", "shadow_search_thread_ms"]) {
                let _ = writeln!(
                    out,
                    "of the shade phase, shadow ray searches alone: {} ({search:.1} ms thread time)",
                    ms(&["phases", "shadow_search_ms"])
                );
            }
        }
        (_, _, Some(_)) => {
            let _ = writeln!(out, "trace/shade: GPU time of the trace and shade kernels (timestamp queries)");
        }
        _ => {
            let why = if v["backend"].as_str() == Some("gpu") {
                "the adapter has no timestamp queries"
            } else {
                "this renderer does not time them apart"
            };
            let _ = writeln!(out, "trace/shade: not measured ({why})");
        }
    }
    let _ = writeln!(
        out,
        "{:<8} {:>12} {:>10} {:>10} {:>10} {:>14}",
        "rays", "count", "cells/ray", "top cells", "tests/ray", "mailbox skips"
    );
    let tree = v.get("ray_tree").is_some_and(|t| !t.is_null());
    let kinds: &[&str] = if tree {
        &["primary", "shadow", "reflection", "refraction", "indirect", "glossy"]
    } else {
        &["primary", "shadow"]
    };
    for &kind in kinds {
        let path: &[&str] = if tree && matches!(kind, "reflection" | "refraction" | "indirect" | "glossy") {
            &["ray_tree", kind]
        } else {
            &[kind]
        };
        let f = |k: &str| num(&[path, &[k]].concat()).unwrap_or(0.0);
        let _ = writeln!(
            out,
            "{kind:<8} {:>12} {:>10.2} {:>10.2} {:>10.2} {:>14.2}",
            f("rays"),
            f("cells_per_ray"),
            f("top_cells_per_ray"),
            f("tests_per_ray"),
            f("mailbox_skips_per_ray")
        );
    }
    let secondary = num(&["ray_tree", "reflection", "rays"]).unwrap_or(0.0)
        + num(&["ray_tree", "refraction", "rays"]).unwrap_or(0.0)
        + num(&["ray_tree", "indirect", "rays"]).unwrap_or(0.0)
        + num(&["ray_tree", "glossy", "rays"]).unwrap_or(0.0);
    let rays = num(&["primary", "rays"]).unwrap_or(0.0) + num(&["shadow", "rays"]).unwrap_or(0.0) + secondary;
    let tests = rays * num(&["mean_tests_per_ray"]).unwrap_or(0.0);
    if tree {
        let _ = writeln!(
            out,
            "ray tree: max depth {}, {:.2} rays per pixel ({:.2} reflection, refraction, indirect and glossy)",
            num(&["ray_tree", "max_depth"]).unwrap_or(0.0),
            num(&["ray_tree", "rays_per_pixel"]).unwrap_or(0.0),
            num(&["ray_tree", "secondary_rays_per_pixel"]).unwrap_or(0.0)
        );
    }
    let _ = writeln!(
        out,
        "cost: {} camera rays + {} shadow rays{} = {:.3} M rays, {:.3} M triangle tests, {:.2} Mrays/s",
        num(&["primary", "rays"]).unwrap_or(0.0),
        num(&["shadow", "rays"]).unwrap_or(0.0),
        if tree { format!(" + {secondary} reflection and refraction rays") } else { String::new() },
        rays / 1e6,
        tests / 1e6,
        num(&["mrays_per_s"]).unwrap_or(0.0),
    );
    out
}
