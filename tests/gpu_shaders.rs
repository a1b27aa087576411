//! Shader checks that need no GPU: naga parses and validates every joined module, and every
//! struct shared with WGSL has the same size and member offsets on both sides.

use gridtrace::gpu::{layout, shaders};

fn parse(name: &str, source: &str) -> naga::Module {
    naga::front::wgsl::parse_str(source).unwrap_or_else(|e| {
        panic!("{name}: WGSL parse error:\n{}", e.emit_to_string_with_path(source, name));
    })
}

#[test]
fn every_joined_module_parses_and_validates() {
    for (name, source) in shaders::modules() {
        let module = parse(name, &source);
        let flags = naga::valid::ValidationFlags::all();
        // The packet walk needs subgroup operations; its stand-in, and every other module,
        // validates without them.
        let caps = if source.contains("---- shared/packet.wgsl ----") {
            naga::valid::Capabilities::SUBGROUP
        } else {
            naga::valid::Capabilities::empty()
        };
        let mut validator = naga::valid::Validator::new(flags, caps);
        if let Err(e) = validator.validate(&module) {
            panic!("{name}: validation error:\n{}", e.emit_to_string_with_path(&source, name));
        }
        let entries: &[&str] = match name {
            "render" | "render_no_subgroups" => &[shaders::INIT_ENTRY, shaders::ADVANCE_ENTRY],
            "walk_debug" => &[shaders::WALK_ENTRY],
            "band_args" => &[shaders::BAND_ARGS_ENTRY],
            _ => &[shaders::TEXTURE_ENTRY],
        };
        for entry in entries {
            assert!(module.entry_points.iter().any(|e| e.name == *entry), "{name}: no {entry} entry point");
        }
    }
}

#[test]
fn shared_structs_match_their_rust_twins() {
    let source = shaders::render_source(true);
    let module = parse("render", &source);
    for (name, size, fields) in layout::reflection() {
        let ty = module
            .types
            .iter()
            .map(|(_, t)| t)
            .find(|t| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("WGSL has no struct {name}"));
        let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct in WGSL") };
        assert_eq!(*span as usize, size, "{name}: WGSL size {span} != Rust size {size}");
        let wgsl: Vec<(String, usize)> =
            members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize)).collect();
        let rust: Vec<(String, usize)> = fields.iter().map(|(f, o)| (f.to_string(), *o)).collect();
        assert_eq!(wgsl, rust, "{name}: member names/offsets differ (WGSL left, Rust right)");
    }
}

/// Every entry point of the render and embedding modules, specialised as the tracer specialises
/// it (each STAGE, each feature switch on and off), goes through naga's override processing and
/// its SPIR-V writer: a naga bug there would otherwise only show on a device, as a panic.
#[test]
fn every_specialisation_writes_spirv() {
    let switches = ["HAS_LIGHTS", "HAS_NORMALS", "HASHED", "MAILBOX", "LIGHT_BUFFER", "LIGHT_BUFFER_CACHE"];
    let more = ["INDEXED_TRIANGLES", "HAS_AREA_LIGHTS", "COUNTERS", "HAS_TEXTURES", "PACKETS", "TWO_LEVEL"];
    for (name, source) in shaders::modules() {
        if !name.starts_with("render") {
            continue;
        }
        let module = parse(name, &source);
        let entries: Vec<String> = module.entry_points.iter().map(|e| e.name.clone()).collect();
        for (variant, stage) in [(0u32, 0.0), (1, 1.0), (2, 2.0), (3, 0.0)] {
            let on = |i: usize| if (variant + i as u32) % 2 == 0 { 1.0 } else { 0.0 };
            let mut constants: naga::back::PipelineConstants =
                switches.iter().chain(&more).enumerate().map(|(i, s)| (s.to_string(), on(i))).collect();
            constants.insert("STAGE".into(), stage);
            constants.insert("HEAP_CHUNKS".into(), if variant == 3 { 3.0 } else { 1.0 });
            let flags = naga::valid::ValidationFlags::all();
            let info = naga::valid::Validator::new(flags, naga::valid::Capabilities::all()).validate(&module).unwrap();
            let (module, info) = naga::back::pipeline_constants::process_overrides(&module, &info, None, &constants)
                .unwrap_or_else(|e| panic!("{name} {constants:?}: {e}"));
            for entry in &entries {
                let stage = naga::ShaderStage::Compute;
                let pipeline = naga::back::spv::PipelineOptions { shader_stage: stage, entry_point: entry.clone() };
                let options = naga::back::spv::Options::default();
                naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
                    .unwrap_or_else(|e| panic!("{name}:{entry} {constants:?}: {e}"));
            }
        }
    }
}
