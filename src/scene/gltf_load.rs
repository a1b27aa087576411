//! glTF 2.0 import: `.gltf` (external or data-URI buffers) and `.glb`. The node hierarchy is
//! flattened to world space; only what gridtrace models is kept (triangles, normals, material
//! factors and textures, texture coordinates, perspective cameras, punctual lights).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{DMat3, DMat4, DQuat, DVec3, Vec2, Vec3};
use gltf::mesh::Mode;

use super::animation;
use super::gltf_data::{self, Accessed, Expect};
use super::gltf_images::TextureLoader;
use super::{Glossy, Light, LightKind, Material, MaterialTextures, Scene, Specular, GLOSSY_MAX, SMOOTH_ROUGHNESS};
use crate::camera::Camera;
use crate::error::{Error, Result};

/// Extensions gridtrace implements; any other in `extensionsRequired` is refused.
pub const SUPPORTED_EXTENSIONS: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_materials_transmission",
    "KHR_materials_ior",
    "KHR_materials_volume",
    "KHR_texture_transform",
];

/// Options for [`load`].
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Required extensions to ignore by name instead of refusing the file.
    pub ignore_extensions: Vec<String>,
    /// Buffers may only be files inside the scene file's folder (after resolving `..` and
    /// symbolic links). On by default: an application that loads files it did not write (an
    /// upload) must not let a glTF read `/etc/passwd` or `../../secret.bin` into a buffer.
    /// The CLI turns it off unless `--confine-reads` is given, since there the user names
    /// their own files, and asset packs do share buffers across folders.
    pub confine_reads: bool,
    /// Read the base color, emissive and metallic-roughness textures (on by default). Off, no
    /// image is read and materials keep their factors only (`--textures off`).
    pub textures: bool,
    /// Pose the scene at this time (seconds on its animations' timeline, `--time`): every
    /// node's animated translation, rotation and scale evaluated there. `None` (the default)
    /// reads no animation and renders the nodes' own transforms.
    pub time: Option<f32>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { ignore_extensions: Vec::new(), confine_reads: true, textures: true, time: None }
    }
}

/// Loads a `.gltf` or `.glb` file into a world-space [`Scene`].
pub fn load(path: &Path, options: &LoadOptions) -> Result<Scene> {
    let bytes = read_scene_file(path)?;
    let invalid = |message: String| Error::GltfInvalid { path: path.to_owned(), message };
    let (json_bytes, blob) = if bytes.starts_with(b"glTF") {
        let glb = gltf::Glb::from_slice(&bytes).map_err(|e| invalid(e.to_string()))?;
        if glb.header.length as usize != bytes.len() {
            return Err(invalid(format!(
                "the GLB header says the file is {} bytes long, but it is {}",
                glb.header.length,
                bytes.len()
            )));
        }
        (glb.json.into_owned(), glb.bin.map(|b| b.into_owned()))
    } else {
        (bytes, None)
    };
    let mut json: serde_json::Value = serde_json::from_slice(&json_bytes).map_err(|e| invalid(e.to_string()))?;
    check_version(&json).map_err(invalid)?;
    let mut warnings = Vec::new();
    check_required_extensions(path, &mut json, options, &mut warnings)?;
    drop_untargeted_channels(&mut json, &mut warnings);
    let root: gltf::json::Root = serde_json::from_value(json).map_err(|e| invalid(e.to_string()))?;
    // Before the crate's validator, which indexes some arrays unchecked (a POSITION accessor
    // out of range panics there).
    check_structure(&root).map_err(invalid)?;
    let document = gltf::Document::from_json(root).map_err(|e| invalid(describe_gltf_error(&e)))?;

    let base = path.parent().unwrap_or(Path::new("."));
    let mut blob = blob;
    let mut buffers = Vec::new();
    for index in 0..document.as_json().buffers.len() {
        let data = gltf_data::read_buffer(document.as_json(), index, base, options.confine_reads, &mut blob)
            .map_err(|message| Error::GltfBuffer { path: path.to_owned(), index, message })?;
        buffers.push(data);
    }
    if !options.textures {
        note_images(&document, base, &mut warnings);
    }
    let pose = match options.time {
        None => BTreeMap::new(),
        Some(t) if !t.is_finite() => {
            return Err(Error::InvalidSetting(format!("--time must be a finite number of seconds, not {t}")))
        }
        Some(t) => {
            let posed = animation::pose_at(&document, &buffers, f64::from(t)).map_err(invalid)?;
            if document.animations().len() == 0 {
                warnings.push("the scene has no animations: --time changes nothing".into());
            } else if f64::from(t) > posed.end {
                warnings.push(format!(
                    "--time {t} is past the animations' end ({:.3} s): they hold their last keys",
                    posed.end
                ));
            }
            if posed.weight_channels > 0 {
                warnings.push(format!(
                    "{} animation channel(s) animate morph-target weights, which gridtrace does not: left at rest",
                    posed.weight_channels
                ));
            }
            posed.nodes
        }
    };

    let mut loader = Loader {
        path: path.to_owned(),
        root: document.as_json(),
        buffers: &buffers,
        scene: Scene { warnings, ..Default::default() },
        skipped_modes: BTreeMap::new(),
        has_normals: false,
        textured_materials: Vec::new(),
        pose,
        positions: Vec::new(),
        camera_eyes: Vec::new(),
        light_positions: Vec::new(),
    };
    loader.scene.posed_at = options.time.filter(|_| !loader.pose.is_empty());
    loader.scene.materials.push(Material::default());
    let mut textures = TextureLoader::new(path, &document, &buffers, base, options.confine_reads);
    let mut material_textures = vec![MaterialTextures::default()];
    let mut textured_emission = 0;
    let mut specular = vec![None];
    let mut glossy = vec![None];
    let mut rough_transmission = 0;
    for m in document.materials() {
        specular.push(specular_of(&m).map_err(|message| Error::GltfInvalid {
            path: path.to_path_buf(),
            message: format!("material {}: {message}", m.index().unwrap_or(0)),
        })?);
        let pbr = m.pbr_metallic_roughness();
        let [r, g, b, _] = pbr.base_color_factor();
        let strength = m.emissive_strength().unwrap_or(1.0);
        let mut own = MaterialTextures {
            metallic_roughness_factor: [pbr.metallic_factor(), pbr.roughness_factor()],
            ..MaterialTextures::default()
        };
        if options.textures {
            if let Some(info) = pbr.base_color_texture() {
                own.base_color = textures.slot(&info)?;
            }
            if let Some(info) = pbr.metallic_roughness_texture() {
                own.metallic_roughness = textures.slot(&info)?;
            }
            if let Some(info) = m.emissive_texture() {
                own.emissive = textures.slot(&info)?;
            }
        }
        // Emission is factor x texture. Without the texture (not read, or its image missing)
        // the factor alone would make the whole surface glow (DamagedHelmet's factor is 1):
        // such emission is left out.
        let emissive = if m.emissive_texture().is_some() && own.emissive.is_none() {
            textured_emission += 1;
            Vec3::ZERO
        } else {
            Vec3::from(m.emissive_factor()) * strength
        };
        loader.scene.materials.push(Material { base_color: Vec3::new(r, g, b), emissive });
        // Glossy where some point may be: a roughness factor above 0 and below GLOSSY_MAX, or
        // a metallic-roughness texture that may bring it below (a missing image does not).
        let roughness = pbr.roughness_factor();
        let is_glossy = roughness > SMOOTH_ROUGHNESS && (roughness < GLOSSY_MAX || own.metallic_roughness.is_some());
        glossy.push(is_glossy.then_some(Glossy { metallic: pbr.metallic_factor(), roughness }));
        rough_transmission += usize::from(is_glossy && m.transmission().is_some_and(|t| t.transmission_factor() > 0.0));
        material_textures.push(own);
    }
    if specular.iter().any(Option::is_some) {
        loader.scene.specular = specular;
    }
    if glossy.iter().any(Option::is_some) {
        loader.scene.glossy = glossy;
    }
    if rough_transmission > 0 {
        loader.scene.warnings.push(format!(
            "{rough_transmission} material(s) are rough and transmissive: rough transmission is not modelled, they \
             render as glossy opaque dielectrics"
        ));
    }
    if textured_emission > 0 {
        let why = if options.textures { "whose image is missing" } else { "and textures are off" };
        loader
            .scene
            .warnings
            .push(format!("{textured_emission} material(s) emit through a texture {why}: their emission is left out"));
    }
    if textures.missing > 0 {
        loader.scene.warnings.push(format!(
            "{} texture reference(s) name a missing image file: those materials use their factors only",
            textures.missing
        ));
    }
    if textures.other_texcoord > 0 {
        loader.scene.warnings.push(format!(
            "{} texture reference(s) read a TEXCOORD other than TEXCOORD_0, which gridtrace does not: left out",
            textures.other_texcoord
        ));
    }
    let halvings = textures.fit_budget();
    if halvings > 0 {
        loader.scene.warnings.push(format!(
            "the scene's images hold more than {} texels (the texture memory bound): halved {halvings} time(s)",
            super::texture::MAX_TEXELS
        ));
    }
    if !textures.made.is_empty() {
        loader.textured_materials = material_textures
            .iter()
            .map(|t| t.base_color.is_some() || t.emissive.is_some() || t.metallic_roughness.is_some())
            .collect();
        loader.scene.textures = std::mem::take(&mut textures.made);
        loader.scene.images = std::mem::take(&mut textures.decoded);
        loader.scene.material_textures = material_textures;
        loader.scene.texel_table = super::texture::decode_table();
    }
    let roots: Vec<gltf::Node> = match document.default_scene().or_else(|| document.scenes().next()) {
        Some(s) => s.nodes().collect(),
        None => {
            let mut is_child = vec![false; document.nodes().len()];
            for n in document.nodes() {
                for c in n.children() {
                    is_child[c.index()] = true;
                }
            }
            document.nodes().filter(|n| !is_child[n.index()]).collect()
        }
    };
    for node in roots {
        loader.visit(&node, DMat4::IDENTITY, 0)?;
    }
    loader.finish()
}

/// The scene file's bytes; it must be a regular file (not a device or a pipe).
fn read_scene_file(path: &Path) -> Result<Vec<u8>> {
    let read_error = |source| Error::SceneRead { path: path.to_owned(), source };
    let meta = std::fs::metadata(path).map_err(read_error)?;
    if !meta.is_file() {
        return Err(Error::GltfInvalid { path: path.to_owned(), message: "is not a regular file".into() });
    }
    std::fs::read(path).map_err(read_error)
}

/// glTF 2.0 only: `asset.version` must be 2.x and `asset.minVersion`, if given, at most 2.0.
fn check_version(json: &serde_json::Value) -> std::result::Result<(), String> {
    let asset = json.get("asset").ok_or("has no asset object (is it a glTF file?)")?;
    let version = asset.get("version").and_then(|v| v.as_str()).ok_or("asset.version is missing or not a string")?;
    let parse = |v: &str| -> Option<(u32, u32)> {
        let (major, minor) = v.split_once('.')?;
        Some((major.parse().ok()?, minor.parse().ok()?))
    };
    match parse(version) {
        Some((2, _)) => {}
        Some((1, _)) => return Err(format!("is glTF {version}; gridtrace reads glTF 2.0 (convert the file first)")),
        _ => return Err(format!("asset.version \"{version}\" is not a glTF 2.x version")),
    }
    if let Some(min) = asset.get("minVersion") {
        let min = min.as_str().ok_or("asset.minVersion is not a string")?;
        match parse(min) {
            Some((2, 0)) => {}
            Some(_) => {
                return Err(format!("requires glTF {min} (asset.minVersion), newer than the 2.0 gridtrace reads"))
            }
            None => return Err(format!("asset.minVersion \"{min}\" is not a version")),
        }
    }
    Ok(())
}

/// The glTF spec says an animation channel whose target has no `node` is ignored (it may be
/// meant for an extension); the glTF crate refuses such a file ("missing field `node`"). Such
/// channels are removed before the crate parses the file, and an animation left without any
/// channel with them.
fn drop_untargeted_channels(json: &mut serde_json::Value, warnings: &mut Vec<String>) {
    let Some(animations) = json.get_mut("animations").and_then(|a| a.as_array_mut()) else { return };
    let mut dropped = 0;
    for animation in animations.iter_mut() {
        if let Some(channels) = animation.get_mut("channels").and_then(|c| c.as_array_mut()) {
            let before = channels.len();
            channels.retain(|c| c.get("target").is_none_or(|t| t.get("node").is_some()));
            dropped += before - channels.len();
        }
    }
    if dropped > 0 {
        animations.retain(|a| a.get("channels").and_then(|c| c.as_array()).is_none_or(|c| !c.is_empty()));
        warnings.push(format!("ignored {dropped} animation channel(s) without a target node, as glTF says"));
    }
}

/// At most this many triangles after the node hierarchy is flattened (a scene shares meshes
/// between nodes, so a small file can describe far more).
pub const MAX_TRIANGLES: u64 = 1 << 28;

/// What the glTF crate would otherwise panic on or explode into, checked on the parsed JSON:
/// cameras carry the projection their type names; nodes form trees (at most one parent, no
/// root that is also a child: a DAG would be flattened into exponentially many instances);
/// accessors referenced by primitives exist; and the flattened scene has at most
/// [`MAX_TRIANGLES`] triangles.
fn check_structure(root: &gltf::json::Root) -> std::result::Result<(), String> {
    use gltf::json::camera::Type as CameraType;
    use gltf::json::validation::Checked;
    for (i, cam) in root.cameras.iter().enumerate() {
        match cam.type_ {
            Checked::Valid(CameraType::Perspective) if cam.perspective.is_none() => {
                return Err(format!("camera {i} is of type perspective but has no perspective object"))
            }
            Checked::Valid(CameraType::Orthographic) if cam.orthographic.is_none() => {
                return Err(format!("camera {i} is of type orthographic but has no orthographic object"))
            }
            _ => {}
        }
    }
    let mut parent: Vec<Option<usize>> = vec![None; root.nodes.len()];
    for (i, node) in root.nodes.iter().enumerate() {
        for child in node.children.iter().flatten() {
            let c = child.value();
            if c >= root.nodes.len() {
                return Err(format!("node {i} has child {c}, which does not exist"));
            }
            if let Some(p) = parent[c] {
                return Err(format!("node {c} is a child of both node {p} and node {i}; glTF nodes form trees"));
            }
            parent[c] = Some(i);
        }
    }
    for (s, scene) in root.scenes.iter().enumerate() {
        let mut seen = std::collections::BTreeSet::new();
        for n in &scene.nodes {
            let n = n.value();
            if let Some(Some(p)) = parent.get(n) {
                return Err(format!("scene {s} lists node {n} as a root, but it is a child of node {p}"));
            }
            if !seen.insert(n) {
                return Err(format!("scene {s} lists node {n} twice"));
            }
        }
    }
    // Triangles per mesh (an upper bound: strips and fans make count - 2), then per tree.
    let accessor_count = |i: usize| root.accessors.get(i).map(|a| a.count.0);
    let mut mesh_triangles = Vec::with_capacity(root.meshes.len());
    for (m, mesh) in root.meshes.iter().enumerate() {
        let mut total = 0u64;
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            for accessor in primitive.attributes.values().chain(primitive.indices.iter()) {
                if accessor_count(accessor.value()).is_none() {
                    return Err(format!(
                        "mesh {m} primitive {p} uses accessor {}, which does not exist",
                        accessor.value()
                    ));
                }
            }
            let position = primitive
                .attributes
                .get(&Checked::Valid(gltf::Semantic::Positions))
                .and_then(|a| accessor_count(a.value()));
            let corners = primitive.indices.and_then(|a| accessor_count(a.value())).or(position).unwrap_or(0);
            total = total.saturating_add(corners);
        }
        mesh_triangles.push(total / 3 + 1);
    }
    let mut triangles = 0u64;
    for (i, node) in root.nodes.iter().enumerate() {
        // Each node is one instance: with at most one parent, a tree visits it once.
        if let Some(m) = node.mesh {
            triangles = triangles.saturating_add(*mesh_triangles.get(m.value()).unwrap_or(&0));
            if triangles > MAX_TRIANGLES {
                return Err(format!(
                    "the scene has more than {MAX_TRIANGLES} triangles once its nodes are flattened (at node {i})"
                ));
            }
        }
    }
    Ok(())
}

/// The validator can report hundreds of problems; the first few make a readable one-line error.
fn describe_gltf_error(e: &gltf::Error) -> String {
    match e {
        gltf::Error::Validation(errors) => {
            let first: Vec<String> = errors.iter().take(3).map(|(path, err)| format!("{path}: {err}")).collect();
            let more = errors.len().saturating_sub(3);
            let tail = if more > 0 { format!(" (and {more} more)") } else { String::new() };
            format!("{}{tail}", first.join("; "))
        }
        other => other.to_string(),
    }
}

/// Refuses unsupported required extensions (the glTF rule) unless ignored by name; removes the
/// ignored ones so the validator accepts the file.
fn check_required_extensions(
    path: &Path,
    json: &mut serde_json::Value,
    options: &LoadOptions,
    warnings: &mut Vec<String>,
) -> Result<()> {
    let Some(required) = json.get_mut("extensionsRequired").and_then(|v| v.as_array_mut()) else {
        return Ok(());
    };
    let mut ignored = Vec::new();
    for name in required.iter().filter_map(|v| v.as_str()) {
        if SUPPORTED_EXTENSIONS.contains(&name) {
            continue;
        }
        if options.ignore_extensions.iter().any(|i| i == name) {
            ignored.push(name.to_owned());
        } else {
            return Err(Error::UnsupportedExtension { path: path.to_owned(), name: name.to_owned() });
        }
    }
    required.retain(|v| !v.as_str().is_some_and(|n| ignored.iter().any(|i| i == n)));
    if !ignored.is_empty() {
        warnings.push(format!("ignoring required extension(s) {} as asked", ignored.join(", ")));
    }
    Ok(())
}

/// With `--textures off` images are never loaded; say so once, counting missing files.
fn note_images(document: &gltf::Document, base: &Path, warnings: &mut Vec<String>) {
    let images = document.images().len();
    if images == 0 {
        return;
    }
    let missing = document
        .images()
        .filter(|img| match img.source() {
            gltf::image::Source::Uri { uri, .. } => !uri.starts_with("data:") && !base.join(uri).exists(),
            gltf::image::Source::View { .. } => false,
        })
        .count();
    warnings.push(format!(
        "{images} image(s) not read (textures are off){}",
        if missing > 0 { format!("; {missing} of them missing on disk") } else { String::new() }
    ));
}

struct Loader<'a> {
    path: PathBuf,
    root: &'a gltf::json::Root,
    buffers: &'a [Vec<u8>],
    scene: Scene,
    skipped_modes: BTreeMap<&'static str, usize>,
    has_normals: bool,
    /// Per material (ours: 0 is the default), whether it samples a texture; empty when none does.
    textured_materials: Vec<bool>,
    /// The animated nodes' poses at `--time` (empty without it).
    pose: BTreeMap<usize, animation::NodePose>,
    /// World-space positions, camera eyes and light positions in f64: node transforms are
    /// composed and applied in f64, and the scene is recentred before rounding to f32.
    positions: Vec<DVec3>,
    camera_eyes: Vec<DVec3>,
    light_positions: Vec<DVec3>,
}

/// A scene whose centre lies farther from the origin than this many times its size is
/// recentred: traced in a frame centred on it, so f32 keeps its precision for the geometry.
const RECENTRE_RATIO: f64 = 4.0;

/// Deeper than any sane hierarchy; a cycle in a malformed file would otherwise recurse forever.
const MAX_NODE_DEPTH: usize = 256;

impl Loader<'_> {
    fn visit(&mut self, node: &gltf::Node, parent: DMat4, depth: usize) -> Result<()> {
        if depth > MAX_NODE_DEPTH {
            return Err(Error::GltfInvalid {
                path: self.path.clone(),
                message: format!("node hierarchy deeper than {MAX_NODE_DEPTH} at node {} (a cycle?)", node.index()),
            });
        }
        let local = match self.pose.get(&node.index()) {
            // Animated: the node's own components where a channel does not replace them.
            Some(pose) => {
                let (t, r, s) = node.transform().decomposed();
                DMat4::from_scale_rotation_translation(
                    pose.scale.unwrap_or(DVec3::from_array(s.map(f64::from))),
                    pose.rotation.unwrap_or(DQuat::from_array(r.map(f64::from))),
                    pose.translation.unwrap_or(DVec3::from_array(t.map(f64::from))),
                )
            }
            None => DMat4::from_cols_array_2d(&node.transform().matrix().map(|column| column.map(f64::from))),
        };
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            for primitive in mesh.primitives() {
                self.add_primitive(&mesh, &primitive, &world)?;
            }
        }
        if let Some(cam) = node.camera() {
            match cam.projection() {
                gltf::camera::Projection::Perspective(p) => {
                    let (eye, camera) = camera_from_node(&world, p.yfov());
                    self.camera_eyes.push(eye);
                    self.scene.cameras.push(camera);
                    self.scene.camera_aspect_ratios.push(p.aspect_ratio());
                }
                gltf::camera::Projection::Orthographic(_) => {
                    self.scene.warnings.push(format!("camera {} is orthographic: not supported, skipped", cam.index()))
                }
            }
        }
        if let Some(light) = node.light() {
            let (position, light) = light_from_node(&world, &light);
            self.light_positions.push(position);
            self.scene.lights.push(light);
        }
        for child in node.children() {
            self.visit(&child, world, depth + 1)?;
        }
        Ok(())
    }

    fn add_primitive(&mut self, mesh: &gltf::Mesh, primitive: &gltf::Primitive, world: &DMat4) -> Result<()> {
        let bad = |message: String| Error::BadMesh {
            path: self.path.clone(),
            mesh: mesh.index(),
            mesh_name: mesh.name().unwrap_or("unnamed").to_owned(),
            primitive: primitive.index(),
            message,
        };
        let mode = primitive.mode();
        if matches!(mode, Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip) {
            let name = match mode {
                Mode::Points => "points",
                Mode::Lines => "lines",
                Mode::LineLoop => "line loops",
                _ => "line strips",
            };
            *self.skipped_modes.entry(name).or_default() += 1;
            return Ok(());
        }
        let json = &self.root.meshes[mesh.index()].primitives[primitive.index()];
        let root = self.root;
        let read = |index: usize, expect: Expect| gltf_data::read_accessor(root, self.buffers, index, expect);
        let attribute =
            |semantic: gltf::Semantic| json.attributes.get(&gltf::json::validation::Checked::Valid(semantic));
        let position_accessor =
            attribute(gltf::Semantic::Positions).ok_or_else(|| bad("has no POSITION attribute".into()))?;
        let positions: Vec<Vec3> = match read(position_accessor.value(), Expect::Vec3Float) {
            Ok(Accessed::Vec3(v)) => v.into_iter().map(Vec3::from).collect(),
            Ok(_) => unreachable!("Vec3Float reads Vec3"),
            Err(e) => return Err(bad(format!("POSITION: {e}"))),
        };
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(bad(format!("vertex {i} has a non-finite position")));
        }
        let normals: Option<Vec<Vec3>> = match attribute(gltf::Semantic::Normals) {
            None => None,
            Some(a) => match read(a.value(), Expect::Vec3Float) {
                Ok(Accessed::Vec3(v)) => Some(v.into_iter().map(Vec3::from).collect()),
                Ok(_) => unreachable!("Vec3Float reads Vec3"),
                Err(e) => return Err(bad(format!("NORMAL: {e}"))),
            },
        };
        let indices: Vec<u32> = match json.indices {
            Some(a) => match read(a.value(), Expect::Indices) {
                Ok(Accessed::U32(v)) => v,
                Ok(_) => unreachable!("Indices reads U32"),
                Err(e) => return Err(bad(format!("indices: {e}"))),
            },
            None => (0..positions.len() as u32).collect(),
        };
        if let Some(&i) = indices.iter().find(|&&i| i as usize >= positions.len()) {
            return Err(bad(format!("index {i} is out of range for {} vertices", positions.len())));
        }
        let corners = triangulate(mode, &indices);

        let base = self.positions.len() as u32;
        let world_positions: Vec<DVec3> = positions.iter().map(|&p| world.transform_point3(p.as_dvec3())).collect();
        // Finite locally is not enough: a node transform can carry a vertex beyond f32, where
        // it turns into inf when the scene is rounded and fails much later, far from here
        // ("camera has non-finite values"). Within f32 range the rounded scene is finite:
        // recentring only brings vertices closer to the origin.
        let limit = f32::MAX as f64;
        if let Some(i) = world_positions.iter().position(|p| !p.is_finite() || p.abs().max_element() > limit) {
            let p = world_positions[i];
            return Err(bad(format!(
                "vertex {i} has a non-finite world position: the node transform takes it to ({:e}, {:e}, {:e}), \
                 beyond f32 range",
                p.x, p.y, p.z
            )));
        }
        self.positions.extend(world_positions);
        let world_normals: Vec<Vec3> = match &normals {
            Some(n) if n.len() == positions.len() => world_normals(world, n),
            _ => vec![Vec3::ZERO; positions.len()],
        };
        if normals.is_some() && !self.has_normals {
            // First primitive with normals: the earlier ones get zero (flat) normals.
            self.scene.normals.resize(base as usize, Vec3::ZERO);
            self.has_normals = true;
        }
        if self.has_normals {
            self.scene.normals.extend(world_normals);
        }
        let material = primitive.material().index().map_or(0, |i| i as u32 + 1);
        if !self.textured_materials.is_empty() {
            // Texture coordinates are kept for every vertex once any material is textured;
            // a primitive without TEXCOORD_0, or whose material has no texture, gets (0, 0).
            let mut uv = vec![Vec2::ZERO; positions.len()];
            if self.textured_materials.get(material as usize).copied().unwrap_or(false) {
                if let Some(a) = attribute(gltf::Semantic::TexCoords(0)) {
                    match read(a.value(), Expect::Vec2Texcoord) {
                        Ok(Accessed::Vec2(v)) if v.len() == positions.len() => {
                            // Within 1e18 the interpolated coordinate times an image side stays
                            // finite on both paths (no inf - inf), whatever the weights.
                            if let Some(i) = v.iter().position(|t| !(t[0].abs() <= 1e18 && t[1].abs() <= 1e18)) {
                                return Err(bad(format!(
                                    "vertex {i} has a TEXCOORD_0 that is non-finite or beyond 1e18"
                                )));
                            }
                            uv = v.into_iter().map(Vec2::from).collect();
                        }
                        Ok(Accessed::Vec2(v)) => {
                            return Err(bad(format!(
                                "TEXCOORD_0 has {} elements for {} vertices",
                                v.len(),
                                positions.len()
                            )))
                        }
                        Ok(_) => unreachable!("Vec2Texcoord reads Vec2"),
                        Err(e) => return Err(bad(format!("TEXCOORD_0: {e}"))),
                    }
                }
            }
            self.scene.texcoords.extend(uv);
        }
        for t in corners.chunks_exact(3) {
            self.scene.triangles.push([base + t[0], base + t[1], base + t[2]]);
            self.scene.triangle_materials.push(material);
        }
        Ok(())
    }

    fn finish(mut self) -> Result<Scene> {
        if !self.skipped_modes.is_empty() {
            let list: Vec<String> = self.skipped_modes.iter().map(|(k, v)| format!("{v} {k}")).collect();
            let total: usize = self.skipped_modes.values().sum();
            self.scene
                .warnings
                .push(format!("skipped {total} primitive(s) that are not triangles: {}", list.join(", ")));
        }
        if self.has_normals {
            self.scene.normals.resize(self.positions.len(), Vec3::ZERO);
        }
        if self.scene.triangles.is_empty() {
            return Err(Error::EmptyScene { path: self.path });
        }
        self.recentre();
        // A glTF camera has a direction, not a target: put the target as far along the view
        // direction as the scene's centre, so overriding only --eye or --up keeps a sane view.
        let centre = self.scene.bounds().center();
        for cam in &mut self.scene.cameras {
            let forward = cam.target - cam.eye;
            cam.target = cam.eye + forward * (centre - cam.eye).length().max(1e-3);
        }
        Ok(self.scene)
    }
}

impl Loader<'_> {
    /// Rounds the f64 world positions to f32, in a frame centred on the scene when it lies far
    /// from the origin (more than RECENTRE_RATIO times its size): there f32's spacing would be
    /// a visible fraction of the scene (7.8 mm at 1e5 m), and a scene placed far away by its
    /// node transforms would not render as the same scene near the origin.
    fn recentre(&mut self) {
        let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
        for p in &self.positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        let (centre, size) = ((lo + hi) * 0.5, (hi - lo).max_element());
        if centre.abs().max_element() > RECENTRE_RATIO * size {
            self.scene.origin = centre;
            self.scene.warnings.push(format!(
                "the scene lies {:.3e} from the origin, {:.0} times its size: traced in a frame centred on it \
                 (world = local + ({:.6}, {:.6}, {:.6}); --eye and --target stay in world coordinates)",
                centre.length(),
                centre.length() / size.max(f64::MIN_POSITIVE),
                centre.x,
                centre.y,
                centre.z
            ));
        }
        let origin = self.scene.origin;
        self.scene.positions = self.positions.iter().map(|p| (*p - origin).as_vec3()).collect();
        for (camera, eye) in self.scene.cameras.iter_mut().zip(&self.camera_eyes) {
            let forward = camera.target - camera.eye;
            camera.eye = (*eye - origin).as_vec3();
            camera.target = camera.eye + forward;
        }
        for (light, position) in self.scene.lights.iter_mut().zip(&self.light_positions) {
            light.position = (*position - origin).as_vec3();
        }
    }
}

/// Normals to world space by the inverse transpose of the node matrix, normalized. In f64 like
/// the positions: in f32 the determinant of a node scale below about 1e-13 or above 1e13
/// underflows or overflows and the inverse is lost. A normal that is zero or non-finite (in
/// the file, or under a singular matrix: a zero scale that hides a node) comes out zero, which
/// `Scene::normals` defines as shaded flat, never NaN.
fn world_normals(world: &DMat4, normals: &[Vec3]) -> Vec<Vec3> {
    let linear = DMat3::from_mat4(*world);
    let det = linear.determinant();
    let normal_matrix = if det != 0.0 && det.is_finite() { linear.inverse().transpose() } else { DMat3::ZERO };
    normals.iter().map(|&v| (normal_matrix * v.as_dvec3()).normalize_or_zero().as_vec3()).collect()
}

/// Triangle corner indices for the triangle modes; strips and fans are converted.
fn triangulate(mode: Mode, indices: &[u32]) -> Vec<u32> {
    match mode {
        Mode::TriangleStrip => (2..indices.len())
            .flat_map(|i| {
                // Every other triangle of a strip is flipped to keep a consistent winding.
                if i % 2 == 0 {
                    [indices[i - 2], indices[i - 1], indices[i]]
                } else {
                    [indices[i - 1], indices[i - 2], indices[i]]
                }
            })
            .collect(),
        Mode::TriangleFan => (2..indices.len()).flat_map(|i| [indices[0], indices[i - 1], indices[i]]).collect(),
        _ => indices[..indices.len() / 3 * 3].to_vec(),
    }
}

/// A glTF camera looks down its local -Z with local +Y up. Returns its f64 eye too (the
/// camera's own eye is set when the scene is recentred).
fn camera_from_node(world: &DMat4, yfov: f32) -> (DVec3, Camera) {
    let eye = world.transform_point3(DVec3::ZERO);
    let forward = world.transform_vector3(-DVec3::Z).normalize_or_zero().as_vec3();
    let up = world.transform_vector3(DVec3::Y).normalize_or_zero().as_vec3();
    (eye, Camera { eye: Vec3::ZERO, target: forward, up, yfov })
}

/// A light and its f64 world position (set in the light when the scene is recentred).
fn light_from_node(world: &DMat4, light: &gltf::khr_lights_punctual::Light) -> (DVec3, Light) {
    let position = world.transform_point3(DVec3::ZERO);
    let kind = match light.kind() {
        gltf::khr_lights_punctual::Kind::Point => LightKind::Point,
        gltf::khr_lights_punctual::Kind::Directional => LightKind::Directional,
        gltf::khr_lights_punctual::Kind::Spot { inner_cone_angle, outer_cone_angle } => {
            LightKind::Spot { inner_cone: inner_cone_angle, outer_cone: outer_cone_angle }
        }
    };
    let light = Light {
        kind,
        position: Vec3::ZERO,
        direction: world.transform_vector3(-DVec3::Z).normalize_or_zero().as_vec3(),
        color: Vec3::from(light.color()),
        intensity: light.intensity(),
        range: light.range(),
    };
    (position, light)
}

/// The ray-tree part of a glTF material: `None` unless it is perfectly smooth
/// ([`SMOOTH_ROUGHNESS`]). Out-of-range factors are an error (the message, without the file).
fn specular_of(m: &gltf::Material) -> std::result::Result<Option<Specular>, String> {
    let pbr = m.pbr_metallic_roughness();
    let transmission = m.transmission().map_or(0.0, |t| t.transmission_factor());
    let ior = m.ior().unwrap_or(1.5);
    let metallic = pbr.metallic_factor();
    for (what, v) in [("metallicFactor", metallic), ("transmissionFactor", transmission)] {
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("{what} {v} must be between 0 and 1"));
        }
    }
    if !(ior.is_finite() && ior >= 1.0) {
        return Err(format!("KHR_materials_ior ior {ior} must be a number of at least 1"));
    }
    let volume = m.volume();
    let thickness = volume.as_ref().map_or(0.0, |v| v.thickness_factor());
    let mut attenuation = Vec3::ZERO;
    if let Some(v) = &volume {
        let (color, distance) = (v.attenuation_color(), v.attenuation_distance());
        if !(thickness.is_finite() && thickness >= 0.0) {
            return Err(format!("KHR_materials_volume thicknessFactor {thickness} must be at least 0"));
        }
        if distance.is_nan() || distance <= 0.0 || color.iter().any(|c| !(0.0..=1.0).contains(c)) {
            return Err(format!(
                "KHR_materials_volume attenuation (distance {distance}, color {color:?}) needs a positive distance and a color in [0, 1]"
            ));
        }
        if distance.is_finite() {
            // Beer-Lambert: color^(d / distance) = exp(-sigma d); a black channel absorbs all
            // but 1e-6 per attenuation distance (a finite coefficient, as the GPU wants).
            let sigma = |c: f32| (-(c.max(1e-6) as f64).ln() / distance as f64) as f32;
            attenuation = Vec3::new(sigma(color[0]), sigma(color[1]), sigma(color[2]));
        }
    }
    if pbr.roughness_factor() > SMOOTH_ROUGHNESS {
        return Ok(None);
    }
    let thin = thickness == 0.0;
    Ok(Some(Specular { metallic, transmission, ior, thin, attenuation: if thin { Vec3::ZERO } else { attenuation } }))
}
