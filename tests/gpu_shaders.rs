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
        let mut validator = naga::valid::Validator::new(flags, naga::valid::Capabilities::empty());
        if let Err(e) = validator.validate(&module) {
            panic!("{name}: validation error:\n{}", e.emit_to_string_with_path(&source, name));
        }
        let entries: &[&str] = match name {
            "render" => &[shaders::TRACE_ENTRY, shaders::SHADE_ENTRY, shaders::FUSED_ENTRY],
            "walk_debug" => &[shaders::WALK_ENTRY],
            _ => &[shaders::TEXTURE_ENTRY],
        };
        for entry in entries {
            assert!(module.entry_points.iter().any(|e| e.name == *entry), "{name}: no {entry} entry point");
        }
    }
}

#[test]
fn shared_structs_match_their_rust_twins() {
    let source = shaders::render_source();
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
