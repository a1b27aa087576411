//! Embedding the GPU tracer in an application's own frame loop: the application makes its own
//! device, asks the tracer to render into its own HDR storage texture each frame while the camera
//! orbits, runs its own post-process pass (exposure, vignette, sRGB) and writes the last frame.
//!
//! `cargo run --release --example embed -- scenes/cornell-box.gltf /tmp/embed.png`

use glam::Vec3;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::job::{Backend, JobSettings, Prepared};

const WIDTH: u32 = 320;
const HEIGHT: u32 = 240;
const FRAMES: u32 = 8;

/// The application's own post-process pass: HDR in, display-ready 8-bit out.
const POST: &str = r#"
@group(0) @binding(0) var hdr: texture_2d<f32>;
@group(0) @binding(1) var ldr: texture_storage_2d<rgba8unorm, write>;

fn srgb(x: f32) -> f32 {
    let c = clamp(x, 0.0, 1.0);
    return select(1.055 * pow(c, 1.0 / 2.4) - 0.055, 12.92 * c, c <= 0.0031308);
}

@compute @workgroup_size(8, 8, 1)
fn post(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(hdr);
    if gid.x < size.x && gid.y < size.y {
        let c = textureLoad(hdr, vec2<i32>(gid.xy), 0);
        let uv = vec2<f32>(gid.xy) / vec2<f32>(size) - 0.5;
        let vignette = 1.0 - 0.6 * dot(uv, uv);
        let v = c.rgb * 1.4 * vignette;
        textureStore(ldr, vec2<i32>(gid.xy), vec4<f32>(srgb(v.r), srgb(v.g), srgb(v.b), 1.0));
    }
}
"#;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scene_path = args.get(1).map(String::as_str).unwrap_or("scenes/cornell-box.gltf");
    let out_path = args.get(2).map(String::as_str).unwrap_or("embed.png");

    // The application's own device: nothing here comes from gridtrace.
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))?;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default()))?;
    println!("adapter: {}", adapter.get_info().name);

    // The scene as `gridtrace render --gpu` prepares it (its first camera or one framing it, a
    // default light if it has none, the two-level grid); the tracer goes on our own device.
    let job = JobSettings { backend: Backend::Gpu, width: Some(WIDTH), height: Some(HEIGHT), ..JobSettings::default() };
    let prepared = Prepared::new(scene_path.as_ref(), &job, &|_| {})?;
    let (scene, base) = (&prepared.scene, prepared.camera);
    let accel = prepared.structure.as_accel();
    let mut tracer = GpuTracer::new(&device, &queue, scene, accel, GpuOptions::default())?;

    let texture = |format, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: None,
            size: wgpu::Extent3d { width: WIDTH, height: HEIGHT, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    use wgpu::TextureUsages as U;
    let hdr = texture(wgpu::TextureFormat::Rgba16Float, U::STORAGE_BINDING | U::TEXTURE_BINDING);
    let ldr = texture(wgpu::TextureFormat::Rgba8Unorm, U::STORAGE_BINDING | U::COPY_SRC);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("post"),
        source: wgpu::ShaderSource::Wgsl(POST.into()),
    });
    let post = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("post"),
        layout: None,
        module: &module,
        entry_point: Some("post"),
        compilation_options: Default::default(),
        cache: None,
    });
    let hdr_view = hdr.create_view(&Default::default());
    let ldr_view = ldr.create_view(&Default::default());
    let post_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("post"),
        layout: &post.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&hdr_view) },
            wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&ldr_view) },
        ],
    });
    let row_bytes = (WIDTH * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("png"),
        size: (row_bytes * HEIGHT) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });

    let start = std::time::Instant::now();
    for frame_index in 0..FRAMES {
        // Orbit the eye around the target: only the camera uniform changes between frames.
        let angle = 0.35 * (frame_index as f32 / (FRAMES - 1) as f32 - 0.5);
        let offset = base.eye - base.target;
        let rotated = Vec3::new(
            offset.x * angle.cos() + offset.z * angle.sin(),
            offset.y,
            -offset.x * angle.sin() + offset.z * angle.cos(),
        );
        let camera = gridtrace::camera::Camera { eye: base.target + rotated, ..base };
        tracer.render_to_texture(&camera.frame(WIDTH, HEIGHT)?, &hdr)?;
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(&post);
            pass.set_bind_group(0, &post_group, &[]);
            pass.dispatch_workgroups(WIDTH.div_ceil(8), HEIGHT.div_ceil(8), 1);
        }
        if frame_index == FRAMES - 1 {
            encoder.copy_texture_to_buffer(
                ldr.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(row_bytes),
                        rows_per_image: None,
                    },
                },
                ldr.size(),
            );
        }
        queue.submit([encoder.finish()]);
    }
    readback.slice(..).map_async(wgpu::MapMode::Read, |r| r.expect("map the frame"));
    let wait = wgpu::PollType::Wait { submission_index: None, timeout: Some(std::time::Duration::from_secs(120)) };
    device.poll(wait)?;
    println!("{FRAMES} frames of {WIDTH}x{HEIGHT} in {:.0} ms", start.elapsed().as_secs_f64() * 1e3);
    let rows = readback.slice(..).get_mapped_range()?;
    let pixels: Vec<u8> = rows.chunks(row_bytes as usize).flat_map(|r| &r[..(WIDTH * 4) as usize]).copied().collect();
    image::save_buffer(out_path, &pixels, WIDTH, HEIGHT, image::ExtendedColorType::Rgba8)?;
    println!("wrote {out_path}");
    Ok(())
}
