//! Where a `--gpu` render's time goes (docs/gpu.md): the compile share of the setup, the
//! render's dispatches and submits, the trace and shade kernels' GPU time (timestamp queries),
//! how busy the cores are (process CPU time / wall time while rendering), and what the budget,
//! i.e. how often a pixel's state is stored and loaded again, costs. Variants run interleaved,
//! best of `rounds`, so the machine's other load hits each alike. The CPU seconds a render
//! costs (all of the process's threads; lavapipe runs the kernels on the CPU) hardly depend on
//! that load, so they compare variants even where the wall times are noisy.
//!
//! `cargo run --release --example gpu_profile -- ../shared/models/Sponza/Sponza.geom.gltf 512 384 3`

use std::time::Instant;

use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::job::{Backend, JobSettings, Prepared};

/// User + system CPU time of this process (all threads) so far, in seconds, from /proc.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which may contain spaces) start at state, field 3.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15, i.e. 11 and 12 after the state; 100 ticks per s.
    (ticks(11) + ticks(12)) / 100.0
}

fn main() -> Result<(), gridtrace::Error> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map(String::as_str).unwrap_or("scenes/cornell-box.gltf");
    let width = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(512);
    let height = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(384);
    let rounds = args.get(4).and_then(|a| a.parse().ok()).unwrap_or(3);
    // The scene as `gridtrace render --gpu` prepares it: its first camera (or one framing it),
    // a default light if it has none, the two-level grid.
    let job = JobSettings { backend: Backend::Gpu, width: Some(width), height: Some(height), ..JobSettings::default() };
    let Prepared { scene, structure, frame, settings, .. } = Prepared::new(path.as_ref(), &job, &|_| {})?;
    let accel = structure.as_accel();
    let ctx = GpuContext::new(None)?;
    let features = ctx.adapter.features();
    println!("adapter: {}", ctx.describe());
    println!(
        "LP_NUM_THREADS={}; TIMESTAMP_QUERY {}, INSIDE_ENCODERS {}, INSIDE_PASSES {}",
        std::env::var("LP_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
        features.contains(wgpu::Features::TIMESTAMP_QUERY),
        features.contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS),
        features.contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES),
    );
    let base = GpuOptions::default();
    let variants = [
        ("default (budget 8192)", base),
        ("budget 60000 (state almost never stored)", GpuOptions { budget: 60000, ..base }),
        ("budget 1024 (state stored and loaded often)", GpuOptions { budget: 1024, ..base }),
        ("phase timing (trace, shade timed apart)", GpuOptions { phase_timing: true, ..base }),
        ("counters off", GpuOptions { counters: false, ..base }),
    ];
    let mut tracers = Vec::new();
    for (name, options) in variants {
        let cpu0 = cpu_seconds();
        let t0 = Instant::now();
        let tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, accel, options)?;
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - cpu0);
        let t = tracer.timings();
        println!("setup {name}: {:.0} ms ({:.0} ms compiling), cpu/wall {:.2}", t.upload_ms, t.compile_ms, cpu / wall);
        tracers.push((name, tracer, f64::MAX, 0.0, None, f64::MAX));
    }
    let mut image = None;
    for _ in 0..rounds {
        for (_, tracer, best, ratio, split, least_cpu) in &mut tracers {
            let cpu0 = cpu_seconds();
            let out = tracer.render(&frame, &settings, &|_| {})?;
            let cpu = cpu_seconds() - cpu0;
            *least_cpu = least_cpu.min(cpu);
            let busy = cpu / (out.render_ms / 1e3);
            if out.render_ms < *best {
                (*best, *ratio, *split) = (out.render_ms, busy, out.split);
            }
            match &image {
                None => image = Some(out.color),
                Some(c) => assert!(c == &out.color, "every variant gives the same image"),
            }
        }
    }
    for (name, tracer, best, busy, split, least_cpu) in &tracers {
        let t = tracer.timings();
        let gpu =
            split.map_or(String::new(), |s| format!(", GPU trace {:.0} ms, shade {:.0} ms", s.trace_ms, s.shade_ms));
        println!(
            "render {name}: best {best:.0} ms, cpu/wall {busy:.2}, least cpu {least_cpu:.2} s, {} advance dispatches, {} submits, readback {:.1} ms{gpu}",
            t.advance_dispatches, t.submits, t.readback_ms
        );
    }
    Ok(())
}
