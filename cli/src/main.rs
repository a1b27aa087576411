//! The `gridtrace` command: a thin layer that parses arguments, loads the scene, builds the grid,
//! hands both to a tracer and writes the images. All logic lives in the library.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use glam::Vec3;
use gridtrace::camera::CameraOverrides;
use gridtrace::gpu::GpuContext;
use gridtrace::grid::{GridOptions, Insertion, Storage, DEFAULT_DENSITY, DEFAULT_MAX_CELLS};
use gridtrace::job::{AccelChoice, AovKind, Backend, Event, JobSettings, Outputs, RenderJob};
use gridtrace::light_buffer::LightBufferOptions;
use gridtrace::render::AovSet;
use gridtrace::scene::LoadOptions;
use gridtrace::stats;
use gridtrace::{output, two_level, Error};
use gridtrace_cli::metrics;

#[derive(Parser)]
#[command(name = "gridtrace", version, about = "Ray tracing through a uniform grid, on the CPU or the GPU")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a glTF 2.0 scene (.gltf or .glb) to an image.
    Render(Box<RenderArgs>),
    /// Compare an image against a reference: RMSE and PSNR (linear), mean FLIP.
    Compare(CompareArgs),
    /// Run a benchmark sweep (benches/sweep-quick.json, benches/sweep-full.json).
    Bench(BenchArgs),
    /// Draw the bench plots (and print the scaling slopes) from saved results (bench --out).
    Plot(PlotArgs),
    /// Stack the tiles of `render --tile` (strips of rows, top first) into one image.
    Stitch(StitchArgs),
}

#[derive(Args)]
struct StitchArgs {
    /// The tiles, top strip first: PNG or PFM files of one width, all of one format.
    #[arg(required = true)]
    tiles: Vec<PathBuf>,
    /// The stitched image (the tiles' format), written through a temporary file and a rename.
    #[arg(short, long, value_name = "PATH")]
    output: PathBuf,
}

#[derive(Args)]
struct PlotArgs {
    /// JSON lines written by `gridtrace bench --out`.
    results: PathBuf,
    /// Directory for the PNG plots (created if missing).
    #[arg(long, value_name = "DIR")]
    plots: PathBuf,
}

#[derive(Args)]
struct BenchArgs {
    /// The sweep description (JSON).
    sweep: PathBuf,
    /// Also write one JSON object per configuration to this file (JSON lines).
    #[arg(long, value_name = "PATH")]
    out: Option<PathBuf>,
    /// Write the plots (time-vs-error.png, mrays.png, scaling-triangles.png, scaling-pixels.png)
    /// into this directory (created if missing).
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args)]
struct CompareArgs {
    /// The reference image (.png, .exr or .pfm).
    reference: PathBuf,
    /// The image to measure (.png, .exr or .pfm).
    test: PathBuf,
    /// Write the FLIP error map (magma colors) to this PNG.
    #[arg(long, value_name = "PATH")]
    diff: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct RenderArgs {
    /// The scene: a .gltf (external or embedded buffers) or .glb file.
    scene: PathBuf,
    /// Output image: .png (8-bit sRGB), .exr or .pfm (linear float).
    #[arg(short, long)]
    output: PathBuf,
    /// Render on the CPU (the default).
    #[arg(long, conflicts_with = "gpu")]
    cpu: bool,
    /// Render on the GPU through wgpu compute shaders.
    #[arg(long)]
    gpu: bool,
    /// Render the ground truth: on the CPU, in f64 wherever the image is decided, at 64 samples
    /// per pixel unless --spp asks for more than one (the mailbox and light buffer do not apply).
    #[arg(long, conflicts_with = "gpu")]
    reference: bool,
    /// With --gpu: use the first adapter whose name contains NAME (case-insensitive).
    #[arg(long, value_name = "NAME", requires = "gpu")]
    adapter: Option<String>,
    /// Print what runs where (the GPU adapter and driver) on stderr.
    #[arg(short, long)]
    verbose: bool,
    /// Image width in pixels [default: 640, or from --height and the camera's aspect ratio].
    #[arg(long, allow_negative_numbers = true)]
    width: Option<u32>,
    /// Image height in pixels [default: from the width and the camera's aspect ratio, else 4:3].
    #[arg(long, allow_negative_numbers = true)]
    height: Option<u32>,
    /// Use the scene's camera number N (0-based, in node order).
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    camera: Option<usize>,
    /// Camera position, world space.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    eye: Option<Vec3>,
    /// Point the camera looks at, world space.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    target: Option<Vec3>,
    /// Camera up direction, world space.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    up: Option<Vec3>,
    /// Vertical field of view in degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    fov: Option<f32>,
    /// Samples per pixel (1 traces the pixel centre; more are stratified and jittered).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    spp: u32,
    /// Adaptive supersampling: a quarter of --spp samples (at least 2) in every pixel, then
    /// --spp more where a neighbouring pixel differs by more than THRESHOLD in some channel of
    /// the Reinhard-mapped color c / (1 + c).
    #[arg(long, value_name = "THRESHOLD", conflicts_with = "reference", allow_negative_numbers = true)]
    adaptive: Option<f32>,
    /// Emissive triangles act as area lights, sampled with N shadow rays per shaded point
    /// (chosen by power, uniform on each triangle); 0 (the default): they only glow.
    #[arg(long, value_name = "N", default_value_t = 0, allow_negative_numbers = true)]
    light_samples: u32,
    /// The recursive ray tree: at most N secondary rays (mirror reflection, refraction) per
    /// camera sample below hits on perfectly smooth materials; 0: direct light only.
    #[arg(long, value_name = "N", default_value_t = gridtrace::render::ray_tree::DEFAULT_MAX_DEPTH, allow_negative_numbers = true)]
    max_depth: u32,
    /// Indirect light: at most N diffuse bounces per camera sample, path traced (next-event
    /// estimation at every bounce, Russian roulette after 2); 0: direct light only.
    #[arg(long, value_name = "N", default_value_t = gridtrace::render::ray_tree::DEFAULT_BOUNCES, allow_negative_numbers = true)]
    bounces: u32,
    /// Glossy rays: N continuations of a path at its first hit on a glossy material (GGX,
    /// roughness between 0 and 0.75), each weighted 1/N, one at deeper glossy hits; bounded
    /// by --max-depth, not --bounces; 0: glossy materials are lit directly only.
    #[arg(long, value_name = "N", default_value_t = gridtrace::render::ray_tree::DEFAULT_GLOSSY_SAMPLES, allow_negative_numbers = true)]
    glossy_samples: u32,
    /// Depth of field: a thin lens of diameter D (scene units) instead of the pinhole; the lens
    /// samples are stratified with the pixel samples, so it needs --spp above 1 to blur.
    #[arg(long, value_name = "D", default_value_t = 0.0, allow_negative_numbers = true)]
    aperture: f32,
    /// With --aperture: the distance in focus along the view direction (scene units) [default:
    /// where the ray through the image centre first hits the scene, else the camera's target].
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    focus_distance: Option<f32>,
    /// Pose the scene at T seconds on its animations' timeline (glTF node animations:
    /// translation, rotation, scale; linear, step and cubic-spline keys) [default: the nodes'
    /// own transforms, no animation read].
    #[arg(long, value_name = "T", allow_negative_numbers = true)]
    time: Option<f32>,
    /// Motion blur: keep the shutter open S seconds from --time (or 0): the scene is posed and
    /// its structure rebuilt at each of --shutter-samples instants, and the images averaged.
    #[arg(long, value_name = "S", default_value_t = 0.0, allow_negative_numbers = true)]
    shutter: f32,
    /// With --shutter: the instants (time samples), one per equal part of the shutter; each
    /// takes an equal share of --spp [default: spp / 2, between 1 and 16].
    #[arg(long, value_name = "K")]
    shutter_samples: Option<u32>,
    /// Render frames A to B of the scene's animations (both included): frame f is posed at
    /// f / --fps seconds and written to the output path with its number in place of the last
    /// run of '#' in the file name (frame_####.png). Each file appears complete or not at all,
    /// so a killed task can simply run again.
    #[arg(long, value_name = "A..B")]
    frames: Option<String>,
    /// With --frames: frames per second of the animations' timeline [default: 24].
    #[arg(long, value_name = "F")]
    fps: Option<f32>,
    /// Render only strip I (from 0) of N strips of the image's rows, exactly those rows of the
    /// whole render: the output is the strip. `gridtrace stitch` stacks the strips into the
    /// image. With --frames, every frame's strip I.
    #[arg(long, value_name = "I/N")]
    tile: Option<String>,
    /// Seed of the sample jitter.
    #[arg(long, default_value_t = 0x5eed, allow_negative_numbers = true)]
    seed: u64,
    /// Acceleration structure: the uniform grid, or a two-level grid (a coarse top grid whose
    /// non-empty cells hold their own grids). auto: two-level on the CPU and the GPU (measured
    /// faster on the shared models, docs/gpu.md), the grid for --reference.
    #[arg(long, value_enum, default_value_t = AccelArg::Auto)]
    accel: AccelArg,
    /// Grid density lambda: cells per triangle.
    #[arg(long, value_name = "LAMBDA", default_value_t = DEFAULT_DENSITY, allow_negative_numbers = true)]
    grid_density: f32,
    /// Two-level grid: top cells per triangle.
    #[arg(long, value_name = "LAMBDA", default_value_t = two_level::DEFAULT_TOP_DENSITY, allow_negative_numbers = true)]
    top_density: f32,
    /// Two-level grid: leaf cells per triangle of each top cell.
    #[arg(long, value_name = "LAMBDA", default_value_t = two_level::DEFAULT_LEAF_DENSITY, allow_negative_numbers = true)]
    leaf_density: f32,
    /// Explicit grid resolution, overriding --grid-density (two-level: of the top grid).
    #[arg(long, value_name = "NX,NY,NZ", value_parser = parse_dims, allow_hyphen_values = true)]
    grid: Option<[u32; 3]>,
    /// Most cells the grid may have.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_MAX_CELLS, allow_negative_numbers = true)]
    max_cells: u64,
    /// How triangles are put into cells.
    #[arg(long, value_enum, default_value_t = InsertionArg::Bbox)]
    insertion: InsertionArg,
    /// Extra outputs: depth=PATH, prim=PATH, visibility=PATH (.pfm or .exr); repeatable.
    #[arg(long, value_name = "KIND=PATH", value_parser = parse_aov)]
    aov: Vec<(AovKind, PathBuf)>,
    /// Cell storage: dense `cell_start`, a hash table of the non-empty cells, or auto (hashed
    /// when that halves the memory, i.e. more than about 83% of the cells are empty).
    #[arg(long, value_enum, default_value_t = StorageArg::Dense)]
    grid_storage: StorageArg,
    /// Per-ray mailbox: test a triangle that spans several cells once per ray. auto: on for the
    /// CPU, off for the GPU (where it measured slower on lavapipe).
    #[arg(long, value_enum, default_value_t = AutoSwitch::Auto)]
    mailbox: AutoSwitch,
    /// Trace primary rays and point-light shadow rays as packets, slice by slice through the
    /// grid (beam tracing; same image, see docs): on the CPU 8 x 8 pixel blocks (needs the
    /// mailbox), on the GPU the rays of one subgroup (where the device has subgroups). auto: on
    /// for the CPU, off for the GPU (where they measured slower on lavapipe).
    #[arg(long, value_enum, default_value_t = AutoSwitch::Auto)]
    packets: AutoSwitch,
    /// Light buffer: a direction cube of R x R cells per face for each point and spot light (a
    /// parallel R x R grid for directional lights) listing the triangles in each direction;
    /// shadow rays test only their cell's list. Off (0) unless given; `--light-buffer` alone
    /// (or `auto`) picks R by measurement: 256, halved while the lists would hold more than 16
    /// references per triangle and light (see docs/design.md).
    #[arg(long, value_name = "R|auto", default_value = "0", num_args = 0..=1, default_missing_value = "auto",
          value_parser = parse_light_buffer)]
    light_buffer: LightBufferArg,
    /// Light-buffer cache: try each cell's last occluder first (the lecture's on-demand variant).
    #[arg(long, value_enum, default_value_t = Switch::Off)]
    light_buffer_cache: Switch,
    /// Print build and render statistics on stdout: where the cost went, phase by phase and
    /// ray kind by ray kind.
    #[arg(long)]
    stats: bool,
    /// Format of `--stats` (implies it): one JSON object (the default, for tools) or a short
    /// table (for people).
    #[arg(long, value_enum)]
    stats_format: Option<StatsFormat>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
    /// Exposure in stops applied to the PNG (linear outputs are written unscaled).
    #[arg(long, value_name = "EV", default_value_t = 0.0, allow_negative_numbers = true)]
    exposure: f32,
    /// Load the file even though it requires this unsupported extension; repeatable.
    #[arg(long, value_name = "NAME")]
    ignore_extension: Vec<String>,
    /// Read buffers only from inside the scene file's folder (for files you did not write).
    #[arg(long)]
    confine_reads: bool,
    /// Base color, emissive and metallic-roughness textures (PNG, JPEG); off: no image is read
    /// and materials keep their factors only.
    #[arg(long, value_enum, default_value_t = Switch::On)]
    textures: Switch,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Switch {
    On,
    Off,
}

/// `--light-buffer`: a fixed resolution (0: off) or the automatic choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LightBufferArg {
    Fixed(u32),
    Auto,
}

fn parse_light_buffer(s: &str) -> Result<LightBufferArg, String> {
    match s {
        "auto" => Ok(LightBufferArg::Auto),
        _ => s.parse().map(LightBufferArg::Fixed).map_err(|_| format!("'{s}' is not a resolution (a number or auto)")),
    }
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum StatsFormat {
    Json,
    Text,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AutoSwitch {
    Auto,
    On,
    Off,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AccelArg {
    /// Two-level on the CPU and the GPU, the uniform grid for --reference.
    Auto,
    /// The uniform grid.
    Grid,
    /// Top grid + one grid per non-empty top cell.
    TwoLevel,
}

#[derive(Clone, Copy, ValueEnum)]
enum StorageArg {
    Dense,
    Hashed,
    Auto,
}

#[derive(Clone, Copy, ValueEnum)]
enum InsertionArg {
    /// Every cell the triangle's bounding box overlaps.
    Bbox,
    /// Only cells the triangle overlaps (separating-axis test).
    Exact,
}

fn parse_numbers<T: std::str::FromStr>(s: &str, what: &str) -> Result<[T; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || {
        format!(
            "expected three comma-separated {what} like {}",
            if what == "numbers" { "1,2.5,-3" } else { "64,32,48" }
        )
    };
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut out = Vec::with_capacity(3);
    for p in parts {
        out.push(p.parse::<T>().map_err(|_| bad())?);
    }
    out.try_into().map_err(|_| bad())
}

fn parse_vec3(s: &str) -> Result<Vec3, String> {
    let v = Vec3::from(parse_numbers::<f32>(s, "numbers")?);
    if v.is_finite() {
        Ok(v)
    } else {
        Err("components must be finite".into())
    }
}

fn parse_dims(s: &str) -> Result<[u32; 3], String> {
    parse_numbers::<u32>(s, "cell counts")
}

fn parse_aov(s: &str) -> Result<(AovKind, PathBuf), String> {
    let (kind, path) = s.split_once('=').ok_or("expected KIND=PATH, e.g. depth=depth.pfm")?;
    let kind = match kind {
        "depth" => AovKind::Depth,
        "prim" => AovKind::Prim,
        "visibility" => AovKind::Visibility,
        other => return Err(format!("unknown AOV '{other}' (use depth, prim or visibility)")),
    };
    if path.is_empty() {
        return Err("empty AOV path".into());
    }
    Ok((kind, PathBuf::from(path)))
}

fn main() -> ExitCode {
    // Headless (no XDG_RUNTIME_DIR), Mesa's device-selection Vulkan layer can only print
    // "error: XDG_RUNTIME_DIR is invalid" while probing for a display; adapters are chosen
    // here anyway (--adapter). Set before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() && std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            // `gridtrace` alone: the whole help is the useful answer.
            let _ = e.print();
            return ExitCode::from(2);
        }
        Err(e) => {
            // One line: clap's first line names the problem; the usage hint is left out.
            let text = e.render().to_string();
            eprintln!("{}", text.lines().next().unwrap_or("error: invalid arguments"));
            return ExitCode::from(2);
        }
    };
    // For cli/tests/docs.rs, which checks that every command in the docs parses: with this set, the
    // command stops once clap has accepted its arguments, before it reads or writes anything.
    if std::env::var_os("GRIDTRACE_PARSE_ONLY").is_some() {
        return ExitCode::SUCCESS;
    }
    // The last line of defence: a panic anywhere (a bug, or input no check foresaw) still ends
    // in one line and a non-zero exit, and unwinding removes any staged output.
    let panic_message = std::sync::Arc::new(std::sync::Mutex::new(None::<String>));
    let slot = panic_message.clone();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let text = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        let place = info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
        let line = format!("{}{place}", text.lines().next().unwrap_or_default());
        if let Ok(mut s) = slot.lock() {
            s.get_or_insert(line);
        }
    }));
    let result = std::panic::catch_unwind(move || {
        // Lets the tests check this guard on a real panic.
        if std::env::var_os("GRIDTRACE_PANIC_FOR_TEST").is_some() {
            panic!("panic asked for by GRIDTRACE_PANIC_FOR_TEST");
        }
        match cli.command {
            Command::Render(args) => render(*args),
            Command::Compare(args) => compare(args),
            Command::Bench(args) => bench(args),
            Command::Plot(args) => replot(args),
            Command::Stitch(args) => gridtrace::job::tiles::stitch(&args.tiles, &args.output),
        }
    });
    match result {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
        Err(_) => {
            let what = panic_message.lock().ok().and_then(|s| s.clone()).unwrap_or_else(|| "unknown panic".into());
            // A reader that closed our stdout (`| head`) is not a bug: end quietly, as a tool
            // killed by SIGPIPE does (status 128 + 13).
            if what.starts_with("failed printing to stdout") && what.contains("Broken pipe") {
                return ExitCode::from(141);
            }
            eprintln!("error: internal error ({what}); this is a bug in gridtrace, please report it with the input");
            ExitCode::from(70)
        }
    }
}

fn bench(args: BenchArgs) -> Result<(), Error> {
    use gridtrace_cli::bench::{
        embree_row, ratio_row, render_reference, run_config, run_embree, scaling_row, table_row, triangle_series,
        BenchConfig, BenchResult, PreparedScene, ReferenceModel, Sweep, EMBREE_HEADER, RATIO_HEADER, SCALING_HEADER,
        TABLE_HEADER,
    };
    use gridtrace_cli::plot::{self, Scaling};
    let sweep = Sweep::load(&args.sweep)?;
    if let Some(out) = &args.out {
        output::check_writable(out)?;
    }
    if let Some(dir) = &args.plots {
        plot::prepare_dir(dir)?;
    }
    let scenes: Vec<_> = sweep.scenes.iter().filter(|s| s.path().exists()).collect();
    for missing in sweep.scenes.iter().filter(|s| !s.path().exists()) {
        eprintln!("note: {} not found: skipped", missing.path().display());
    }
    let pixels = sweep.scaling_pixels.as_ref().filter(|p| {
        let found = p.scene.exists();
        if !found {
            eprintln!("note: {} not found: the pixel scaling series is skipped", p.scene.display());
        }
        found
    });
    let triangles = sweep.scaling_triangles.as_ref();
    let all_configs = || {
        sweep
            .configs
            .iter()
            .chain(triangles.iter().flat_map(|t| &t.configs))
            .chain(pixels.iter().flat_map(|p| &p.configs))
    };
    let gpu = if all_configs().any(|c| c.backend == "gpu") {
        match GpuContext::new(None) {
            Ok(c) => Some(c),
            Err(e) => {
                eprintln!("note: gpu configurations skipped: {e}");
                None
            }
        }
    } else {
        None
    };
    let total = scenes.len() * sweep.configs.len()
        + triangles.map_or(0, |t| t.triangles.len() * t.configs.len())
        + pixels.map_or(0, |p| p.sizes.len() * p.configs.len());
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total as u64)
    };
    let mut results: Vec<BenchResult> = Vec::new();
    // Runs one configuration, prints its row and keeps it; a configuration that cannot run (a
    // feature missing on a backend) does not stop the sweep: the note says which and why.
    let mut run = |prepared: &PreparedScene,
                   config: &BenchConfig,
                   reference: Option<&gridtrace_cli::bench::Reference>,
                   series: &str| {
        bar.set_message(format!("{} {}", prepared.name, config.name));
        if config.backend == "gpu" && gpu.is_none() {
            bar.inc(1);
            return;
        }
        match run_config(prepared, sweep.repetitions, config, gpu.as_ref(), reference) {
            Ok(mut r) => {
                r.series = series.to_owned();
                let row = if series == "sweep" { table_row(&r) } else { scaling_row(&r) };
                bar.suspend(|| println!("{row}"));
                results.push(r);
            }
            Err(e) => bar.suspend(|| eprintln!("note: {} {} skipped: {e}", prepared.name, config.name)),
        }
        bar.inc(1);
    };
    println!("{TABLE_HEADER}");
    // Embree's figures per scene (name, rates), printed with the ratios after the sweep.
    let mut embree = Vec::new();
    for entry in scenes {
        let (width, height) = entry.size(&sweep);
        let prepared = match PreparedScene::for_entry(entry, width, height) {
            Ok(p) => p,
            Err(e) => {
                bar.suspend(|| eprintln!("note: {} skipped: {e}", entry.path().display()));
                bar.inc(sweep.configs.len() as u64);
                continue;
            }
        };
        let spp = entry.reference_spp(&sweep);
        // One reference per model the configurations need (area lights, bounces, a lens),
        // each rendered the first time a configuration asks for it.
        let mut references: Vec<(ReferenceModel, Option<gridtrace_cli::bench::Reference>)> = Vec::new();
        for config in sweep.configs.iter().filter(|c| entry.in_group(c)) {
            let model = config.reference_model();
            if !references.iter().any(|(m, _)| *m == model) {
                bar.set_message(format!("{} reference, {spp} spp", prepared.name));
                let reference = match render_reference(&prepared, spp, model) {
                    Ok(r) => {
                        let secs = r.render_ms / 1e3;
                        let what = if model == BenchConfig::baseline().reference_model() {
                            String::new()
                        } else {
                            format!(" ({model:?})")
                        };
                        bar.suspend(|| {
                            eprintln!("note: {} reference{what}: CPU, {spp} spp, {secs:.1} s", prepared.name)
                        });
                        Some(r)
                    }
                    Err(e) => {
                        bar.suspend(|| {
                            eprintln!("note: {} has no reference image, so no error metrics: {e}", prepared.name)
                        });
                        None
                    }
                };
                references.push((model, reference));
            }
        }
        for config in &sweep.configs {
            if !entry.in_group(config) {
                bar.inc(1);
                continue;
            }
            if !entry.allows(config) {
                let max = entry.max_spp.unwrap_or(0);
                bar.suspend(|| {
                    eprintln!(
                        "note: {} {} skipped: spp {} is above the scene's max_spp {max}",
                        prepared.name, config.name, config.spp
                    )
                });
                bar.inc(1);
                continue;
            }
            let model = config.reference_model();
            let reference = references.iter().find(|(m, _)| *m == model).and_then(|(_, r)| r.as_ref());
            run(&prepared, config, reference, "sweep");
        }
        if let Some(e) = &sweep.embree {
            bar.set_message(format!("{} embree", prepared.name));
            match run_embree(&prepared, e, sweep.repetitions) {
                Ok(rates) => embree.push((prepared.name.clone(), rates)),
                Err(err) => bar.suspend(|| eprintln!("note: {} embree skipped: {err}", prepared.name)),
            }
        }
    }
    if triangles.is_some() || pixels.is_some() {
        bar.suspend(|| println!("\n{SCALING_HEADER}"));
    }
    if let Some(t) = triangles {
        for prepared in triangle_series(t, &sweep) {
            let prepared = prepared?;
            for config in &t.configs {
                run(&prepared, config, None, Scaling::Triangles.series());
            }
        }
    }
    if let Some(p) = pixels {
        let [w0, h0] = p.sizes.first().copied().unwrap_or([64, 48]);
        match PreparedScene::load(&p.scene, w0, h0) {
            Ok(base) => {
                for &[w, h] in &p.sizes {
                    for config in &p.configs {
                        run(&base.resized(w, h), config, None, Scaling::Pixels.series());
                    }
                }
            }
            Err(e) => bar.suspend(|| eprintln!("note: {} skipped: {e}", p.scene.display())),
        }
    }
    if !embree.is_empty() {
        bar.suspend(|| {
            println!("\n{EMBREE_HEADER}");
            for (scene, rates) in &embree {
                println!("{}", embree_row(scene, rates));
            }
            println!("\n{RATIO_HEADER}");
            for (scene, rates) in &embree {
                for r in results.iter_mut().filter(|r| r.series == "sweep" && &r.scene == scene) {
                    println!("{}", ratio_row(r, rates));
                    r.embree = Some(rates.clone());
                }
            }
        });
    }
    bar.finish_and_clear();
    print_slopes(&results);
    if let Some(out) = &args.out {
        let mut lines = String::new();
        for r in &results {
            lines.push_str(&serde_json::to_string(r).unwrap_or_default());
            lines.push('\n');
        }
        output::write_text(out, &lines)?;
    }
    if let Some(dir) = &args.plots {
        write_plots(dir, &results)?;
    }
    Ok(())
}

fn replot(args: PlotArgs) -> Result<(), Error> {
    let results = gridtrace_cli::bench::read_results(&args.results)?;
    gridtrace_cli::plot::prepare_dir(&args.plots)?;
    print_slopes(&results);
    write_plots(&args.plots, &results)
}

/// The least-squares slopes of the scaling series, one line each on stdout.
fn print_slopes(results: &[gridtrace_cli::bench::BenchResult]) {
    use gridtrace_cli::plot::{self, Scaling};
    for s in [Scaling::Triangles, Scaling::Pixels] {
        for f in plot::scaling_fits(results, s) {
            let x = if s == Scaling::Triangles { "triangles" } else { "pixels" };
            match f.fit {
                Some(fit) => println!(
                    "slope {}: {} time ~ {x}^{:.3} (R^2 {:.3}, {} points)",
                    s.series(),
                    f.label,
                    fit.slope,
                    fit.r2,
                    fit.points
                ),
                None => println!("slope {}: {}: too few points to fit", s.series(), f.label),
            }
        }
    }
}

/// Writes the plots and says on stderr what was written, skipped, and whether text was drawn.
fn write_plots(dir: &std::path::Path, results: &[gridtrace_cli::bench::BenchResult]) -> Result<(), Error> {
    use gridtrace_cli::plot;
    let report = plot::write_plots(dir, results)?;
    if report.font.is_none() {
        eprintln!(
            "note: no font found ({} or GRIDTRACE_FONT): the plots have no text",
            plot::FONT_PATHS.first().unwrap_or(&"")
        );
    }
    for s in &report.skipped {
        eprintln!("note: plot {s}: not written");
    }
    for p in &report.written {
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn compare(args: CompareArgs) -> Result<(), Error> {
    if let Some(d) = &args.diff {
        output::Format::from_path(d, &[output::Format::Png])?;
        output::check_writable(d)?;
        // The diff must not overwrite an image it is computed from.
        let same = |a: &std::path::Path| match (std::fs::canonicalize(a), std::fs::canonicalize(d)) {
            (Ok(a), Ok(d)) => a == d,
            _ => a == d.as_path(),
        };
        if same(&args.reference) || same(&args.test) {
            return Err(Error::InvalidSetting(format!(
                "--diff {} is one of the images compared; name another file",
                d.display()
            )));
        }
    }
    let (w, h, reference) = metrics::read_linear(&args.reference)?;
    let (tw, th, test) = metrics::read_linear(&args.test)?;
    if (w, h) != (tw, th) {
        return Err(Error::InvalidSetting(format!("image sizes differ: {w}x{h} and {tw}x{th}")));
    }
    let c = metrics::compare(w, h, &reference, &test)?;
    if let Some(d) = &args.diff {
        output::write_srgb8(d, w, h, &metrics::flip_error_image(w, h, &reference, &test))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&c).unwrap_or_default());
    } else {
        println!(
            "rmse     {:.6}\npsnr     {:.2} dB\nflip     {:.5}\nmax_abs  {:.6}",
            c.rmse, c.psnr_db, c.flip, c.max_abs
        );
    }
    Ok(())
}

/// The render's progress bar on stderr, counting pixels; hidden (drawing nothing) unless `visible`.
fn progress_bar(total: u64, visible: bool) -> indicatif::ProgressBar {
    if !visible {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} rendering [{bar:40}] {percent}% {eta}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// The job a `render` command describes: its flags, one to one, in the library's terms.
fn render_job(args: &RenderArgs) -> RenderJob {
    let backend = match (args.gpu, args.reference) {
        (true, _) => Backend::Gpu,
        (false, true) => Backend::Reference,
        (false, false) => Backend::Cpu,
    };
    let insertion = match args.insertion {
        InsertionArg::Bbox => Insertion::Bbox,
        InsertionArg::Exact => Insertion::Exact,
    };
    let settings = JobSettings {
        backend,
        adapter: args.adapter.clone(),
        width: args.width,
        height: args.height,
        camera: args.camera,
        overrides: CameraOverrides { eye: args.eye, target: args.target, up: args.up, fov_degrees: args.fov },
        spp: args.spp,
        seed: args.seed,
        adaptive: args.adaptive,
        light_samples: args.light_samples,
        max_depth: args.max_depth,
        bounces: args.bounces,
        glossy_samples: args.glossy_samples,
        aperture: args.aperture,
        focus_distance: args.focus_distance,
        accel: match args.accel {
            AccelArg::Auto => AccelChoice::Auto,
            AccelArg::Grid => AccelChoice::Grid,
            AccelArg::TwoLevel => AccelChoice::TwoLevel,
        },
        grid: GridOptions {
            density: args.grid_density,
            dims: args.grid,
            insertion,
            max_cells: args.max_cells,
            storage: match args.grid_storage {
                StorageArg::Dense => Storage::Dense,
                StorageArg::Hashed => Storage::Hashed,
                StorageArg::Auto => Storage::Auto,
            },
        },
        two_level: two_level::TwoLevelOptions {
            top_density: args.top_density,
            top_dims: args.grid,
            leaf_density: args.leaf_density,
            insertion,
            max_cells: args.max_cells,
        },
        mailbox: match args.mailbox {
            AutoSwitch::Auto => None,
            other => Some(other == AutoSwitch::On),
        },
        packets: match args.packets {
            AutoSwitch::Auto => None,
            other => Some(other == AutoSwitch::On),
        },
        light_buffer: match args.light_buffer {
            LightBufferArg::Fixed(0) => None,
            LightBufferArg::Fixed(resolution) => Some(LightBufferOptions { resolution, ..Default::default() }),
            LightBufferArg::Auto => Some(LightBufferOptions::auto()),
        },
        light_buffer_cache: args.light_buffer_cache == Switch::On,
        aovs: AovSet::default(),
        stats: args.stats || args.stats_format.is_some(),
        load: LoadOptions {
            ignore_extensions: args.ignore_extension.clone(),
            confine_reads: args.confine_reads,
            textures: args.textures == Switch::On,
            time: args.time,
        },
        shutter: args.shutter,
        shutter_samples: args.shutter_samples,
        tile: None,
        // Lets the tests check that a command the device rejects ends in one line, not a panic.
        gpu_fault_for_test: std::env::var_os("GRIDTRACE_GPU_FAULT_FOR_TEST").is_some(),
    };
    let outputs = Outputs { image: args.output.clone(), aovs: args.aov.clone(), exposure: args.exposure };
    RenderJob::new(&args.scene, settings).with_outputs(outputs)
}

fn render(args: RenderArgs) -> Result<(), Error> {
    let mut base = render_job(&args);
    base.settings.tile = args.tile.as_deref().map(gridtrace::job::tiles::Tile::parse).transpose()?;
    let jobs = match &args.frames {
        None if args.fps.is_some() => return Err(Error::InvalidSetting("--fps needs --frames".into())),
        None => vec![base],
        Some(range) => {
            let fps = args.fps.unwrap_or(24.0);
            let range = gridtrace::job::frames::FrameRange::parse(range)?;
            range.iter().map(|f| gridtrace::job::frames::frame_job(&base, f, fps)).collect::<Result<Vec<_>, _>>()?
        }
    };
    for job in &jobs {
        render_one(&args, job)?;
    }
    Ok(())
}

/// Runs one job with the command line's progress bar, warnings and statistics.
fn render_one(args: &RenderArgs, job: &RenderJob) -> Result<(), Error> {
    let show_bar = !args.quiet && std::io::stderr().is_terminal();
    let bar = std::sync::OnceLock::new();
    let rendered = job.run(&|event| match event {
        Event::Warning(w) => eprintln!("warning: {w}"),
        Event::Note(n) => eprintln!("note: {n}"),
        Event::Adapter(a) if args.verbose => eprintln!("gpu adapter: {a}"),
        Event::Adapter(_) => {}
        Event::Start { total } => {
            let _ = bar.set(progress_bar(total, show_bar));
        }
        Event::Progress(pixels) => {
            if let Some(bar) = bar.get() {
                bar.inc(pixels);
            }
        }
        Event::Finish => {
            if let Some(bar) = bar.get() {
                bar.finish_and_clear();
            }
        }
    })?;
    if let Some(json) = rendered.stats {
        match args.stats_format.unwrap_or(StatsFormat::Json) {
            StatsFormat::Json => println!("{}", serde_json::to_string_pretty(&json).unwrap_or_default()),
            StatsFormat::Text => print!("{}", stats::text_report(&json)),
        }
    }
    Ok(())
}
