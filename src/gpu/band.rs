//! Host-side helpers of the band loop: binding buffers, and scattering a band's pixels and
//! counters into the image the CPU path also returns.

use glam::Vec3;

use super::layout::GpuPixel;
use crate::grid::TraversalCounters;
use crate::render::RenderOutput;

/// Scatters a band's pixels (`[x0, y0, width]`) into the image and adds its counters. For
/// spp > 1 the GPU returns the sum of the samples; the division is the CPU's `sum / spp`.
pub(crate) fn merge_band(out: &mut RenderOutput, band: [u32; 3], pixels: &[GpuPixel], spp: u32) {
    let [x0, y0, width] = band;
    for (i, p) in pixels.iter().enumerate() {
        let (lx, ly) = (i as u32 % width, i as u32 / width);
        let index = (y0 + ly) as usize * out.width as usize + (x0 + lx) as usize;
        let color = Vec3::new(p.color[0], p.color[1], p.color[2]);
        out.color[index] = if spp == 1 { color } else { color / spp as f32 };
        let hit = p.prim != u32::MAX;
        if let Some(d) = &mut out.depth {
            d[index] = if hit { p.depth } else { f32::INFINITY };
        }
        if let Some(d) = &mut out.prim {
            d[index] = if hit { p.prim as f32 } else { -1.0 };
        }
        if let Some(d) = &mut out.visibility {
            d[index] = p.color[3];
        }
        let add = |c: &mut TraversalCounters, [rays, cells, tests, non_finite, skips]: [u32; 5]| {
            c.add(&TraversalCounters {
                rays: rays as u64,
                cells: cells as u64,
                tests: tests as u64,
                non_finite: non_finite as u64,
                mailbox_skips: skips as u64,
                ..TraversalCounters::default()
            })
        };
        let primary = [p.primary_rays, p.primary_cells, p.primary_tests, p.primary_non_finite, p.primary_mailbox_skips];
        add(&mut out.primary, primary);
        add(
            &mut out.shadow,
            [p.shadow_rays, p.shadow_cells, p.shadow_tests, p.shadow_non_finite, p.shadow_mailbox_skips],
        );
        out.shadow.light_buffer_empty += p.light_buffer_empty as u64;
        add(&mut out.reflection, [p.reflection_rays, p.reflection_cells, p.reflection_tests, 0, 0]);
        add(&mut out.refraction, [p.refraction_rays, p.refraction_cells, p.refraction_tests, 0, 0]);
        add(&mut out.indirect, [p.indirect_rays, p.indirect_cells, p.indirect_tests, 0, 0]);
        add(&mut out.glossy, [p.glossy_rays, p.glossy_cells, p.glossy_tests, 0, 0]);
        out.shadow.light_buffer_cache_hits += p.light_buffer_cache_hits as u64;
    }
}

/// A bind group binding `buffers` whole, in order, to bindings 0, 1, 2, ...
pub(crate) fn bind_all(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(label), layout, entries: &entries })
}
