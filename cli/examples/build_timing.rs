//! Times the two-level grid's build (and, with `--features embree`, Embree's MEDIUM build of the
//! same triangles) on each scene, interleaved, and prints medians of wall time and of CPU time
//! summed over the process's threads (steadier than wall time on a shared machine), with a hash
//! of the built arrays so two versions of the build can be checked byte for byte.
//!
//! ```sh
//! cargo run --release -p gridtrace-cli --features embree --example build_timing -- 15 ../shared/models/Sponza/Sponza.geom.gltf
//! ```

use std::hash::{DefaultHasher, Hash, Hasher};
use std::time::Instant;

use gridtrace::scene::{self, LoadOptions};
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};

/// CPU time of all the process's threads so far, in milliseconds (Linux `schedstat`).
fn cpu_ms() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    let mut ns = 0u64;
    for task in tasks.flatten() {
        if let Ok(s) = std::fs::read_to_string(task.path().join("schedstat")) {
            ns += s.split_whitespace().next().and_then(|x| x.parse().ok()).unwrap_or(0);
        }
    }
    ns as f64 * 1e-6
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Wall and CPU milliseconds of `f`.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (cpu, start) = (cpu_ms(), Instant::now());
    let out = f();
    (out, start.elapsed().as_secs_f64() * 1e3, cpu_ms() - cpu)
}

/// Wall (Embree's own timer, without device creation) and CPU milliseconds of Embree's MEDIUM
/// build of `scene` on rayon's threads.
#[cfg(feature = "embree")]
fn embree_build(scene: &gridtrace::scene::Scene) -> gridtrace::Result<Option<(f64, f64)>> {
    use gridtrace_cli::embree::{EmbreeScene, Quality};
    let (built, _, cpu) = timed(|| EmbreeScene::build(scene, Quality::Medium, rayon::current_num_threads()));
    Ok(Some((built?.build_ms, cpu)))
}

/// Without the `embree` feature there is no Embree to time.
#[cfg(not(feature = "embree"))]
fn embree_build(_: &gridtrace::scene::Scene) -> gridtrace::Result<Option<(f64, f64)>> {
    Ok(None)
}

fn main() -> gridtrace::Result<()> {
    let mut args = std::env::args().skip(1);
    let reps: usize = args.next().and_then(|n| n.parse().ok()).unwrap_or(11);
    let paths: Vec<String> = args.collect();
    let scenes: Vec<_> =
        paths.iter().map(|p| scene::load(p.as_ref(), &LoadOptions::default())).collect::<gridtrace::Result<_>>()?;
    let options = TwoLevelOptions::default();
    // Warm the thread pool.
    let _ = TwoLevelGrid::build(&scenes[0], &options)?;
    let mut grid_times = vec![(Vec::new(), Vec::new()); scenes.len()];
    let mut embree_times = vec![(Vec::new(), Vec::new()); scenes.len()];
    let mut hashes = vec![0u64; scenes.len()];
    for _ in 0..reps {
        for (i, scene) in scenes.iter().enumerate() {
            let (grid, wall, cpu) = timed(|| TwoLevelGrid::build(scene, &options));
            let grid = grid?;
            grid_times[i].0.push(wall);
            grid_times[i].1.push(cpu);
            let mut h = DefaultHasher::new();
            bytemuck::cast_slice::<_, u8>(&grid.sub_grids).hash(&mut h);
            grid.cell_start.hash(&mut h);
            grid.prim_ids.hash(&mut h);
            hashes[i] = h.finish();
            drop(grid);
            if let Some((wall, cpu)) = embree_build(scene)? {
                embree_times[i].0.push(wall);
                embree_times[i].1.push(cpu);
            }
        }
    }
    println!("| scene | two-level wall / cpu ms | embree medium wall / cpu ms | arrays hash |");
    for (i, path) in paths.iter().enumerate() {
        let name = std::path::Path::new(path).file_stem().unwrap().to_string_lossy();
        let (gw, gc) = (median(grid_times[i].0.clone()), median(grid_times[i].1.clone()));
        let embree = if embree_times[i].0.is_empty() {
            "-".to_string()
        } else {
            format!("{:.1} / {:.1}", median(embree_times[i].0.clone()), median(embree_times[i].1.clone()))
        };
        println!("| {name} | {gw:.1} / {gc:.1} | {embree} | {:016x} |", hashes[i]);
    }
    Ok(())
}
