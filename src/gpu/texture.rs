//! Rendering straight into a caller's storage texture, for applications that embed the tracer
//! in their own frame loop: no readback, the caller's later passes read the texture.

use super::layout::{BandUniform, CameraUniform};
use super::pipeline::make_pipeline;
use super::shaders;
use super::tracer::{Costs, Stage};
use super::GpuTracer;
use crate::camera::CameraFrame;
use crate::error::{Error, Result};
use crate::render::RenderSettings;

impl GpuTracer {
    /// Renders the centre ray of every pixel (one sample, no AOVs) of `frame` into `texture`,
    /// which must have `STORAGE_BINDING` usage, the frame's size, and one of two formats:
    /// `Rgba16Float` (linear radiance) or `Rgba8Unorm` (sRGB-encoded, ready to display, as the
    /// PNG the CPU writes; WebGPU cannot bind `*Srgb` formats for storage). Alpha is 1, or 0
    /// where the driver cut the pixel's work short.
    /// The work is submitted in batches of advance dispatches (`GpuTracer`), and the call
    /// returns once a batch reports no pixel left to run: it waits on a 16-byte live count, never
    /// on the image, and the queue orders the texture's writes before the caller's later
    /// submissions. `examples/embed.rs` is a whole frame loop.
    ///
    /// ```no_run
    /// # use gridtrace::{gpu::{GpuContext, GpuOptions, GpuTracer}, grid::{Grid, GridOptions}, scene};
    /// # let scene = scene::load("model.gltf".as_ref(), &scene::LoadOptions::default())?;
    /// # let grid = Grid::build(&scene, &GridOptions::default())?;
    /// # let ctx = GpuContext::new(None)?;
    /// let (device, queue) = (&ctx.device, &ctx.queue); // or the application's own
    /// let mut tracer = GpuTracer::new(device, queue, &scene, &grid, GpuOptions::default())?;
    /// let hdr = device.create_texture(&wgpu::TextureDescriptor {
    ///     label: Some("hdr"),
    ///     size: wgpu::Extent3d { width: 640, height: 480, depth_or_array_layers: 1 },
    ///     mip_level_count: 1,
    ///     sample_count: 1,
    ///     dimension: wgpu::TextureDimension::D2,
    ///     format: wgpu::TextureFormat::Rgba16Float,
    ///     usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
    ///     view_formats: &[],
    /// });
    /// tracer.render_to_texture(&scene.default_camera().frame(640, 480)?, &hdr)?;
    /// // ... the application's own passes sample `hdr` ...
    /// # Ok::<(), gridtrace::Error>(())
    /// ```
    pub fn render_to_texture(&mut self, frame: &CameraFrame, texture: &wgpu::Texture) -> Result<()> {
        let format = texture.format();
        if shaders::texture_source(format, false).is_none() {
            return Err(Error::Gpu(format!(
                "render_to_texture needs an Rgba16Float or Rgba8Unorm texture, not {format:?}"
            )));
        }
        if !texture.usage().contains(wgpu::TextureUsages::STORAGE_BINDING) {
            return Err(Error::Gpu("render_to_texture needs a texture with STORAGE_BINDING usage".into()));
        }
        let (w, h) = (texture.width(), texture.height());
        if (w, h) != (frame.width, frame.height) {
            return Err(Error::Gpu(format!(
                "texture is {w}x{h} but the camera frame is {}x{}",
                frame.width, frame.height
            )));
        }
        let settings = RenderSettings { width: w, height: h, ..RenderSettings::default() };
        let uniform = CameraUniform::new(frame, &settings);
        self.queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&uniform));
        let (layout, pipeline) = self.texture_kernel(format);
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("output texture"),
            layout: &layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&view) }],
        });
        let rows = self.band_rows(w, h);
        self.ensure_band(w as u64 * rows as u64)?;
        let mut costs = Costs::default();
        for y0 in (0..h).step_by(rows as usize) {
            let height = rows.min(h - y0);
            let band = BandUniform {
                x0: 0,
                y0,
                width: w,
                height,
                budget: self.options.budget,
                samples: 1,
                first: 1,
                _pad0: 0,
            };
            self.queue.write_buffer(&self.band_uniform, 0, bytemuck::bytes_of(&band));
            self.drive_with(&pipeline, Some(&group), Stage::Whole, band, true, None, &mut costs)?;
        }
        Ok(())
    }

    /// The embedding kernel for `format`, compiled on first use with the same specialisation
    /// as the render kernel.
    fn texture_kernel(&mut self, format: wgpu::TextureFormat) -> (wgpu::BindGroupLayout, wgpu::ComputePipeline) {
        if let Some((_, layout, pipeline)) = self.texture_kernels.iter().find(|k| k.0 == format) {
            return (layout.clone(), pipeline.clone());
        }
        let layout = self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("output texture"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::StorageTexture {
                    access: wgpu::StorageTextureAccess::WriteOnly,
                    format,
                    view_dimension: wgpu::TextureViewDimension::D2,
                },
                count: None,
            }],
        });
        let layouts = [&self.scene_layout, &self.frame_layout, &layout];
        let source = shaders::texture_source(format, self.spec.subgroups).expect("format checked by the caller");
        let pipeline = make_pipeline(&self.device, &layouts, &self.spec, source, shaders::TEXTURE_ENTRY);
        self.texture_kernels.push((format, layout.clone(), pipeline.clone()));
        (layout, pipeline)
    }
}
