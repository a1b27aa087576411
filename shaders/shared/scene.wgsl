// Typed reads from the scene heap (see types.wgsl). Words are addressed from 0 across all
// chunks; a vec4 never straddles two chunks because every base and chunk size is a multiple
// of 4 words. With HEAP_CHUNKS = 1 (every scene that fits one binding) the chunk choice folds
// away at pipeline creation.

fn scene_vec4(word: u32) -> vec4<u32> {
    let v = word >> 2u;
    if HEAP_CHUNKS == 1u {
        return heap0[v];
    }
    let local = v & ((1u << (HEAP_SHIFT - 2u)) - 1u);
    let chunk = v >> (HEAP_SHIFT - 2u);
    var r: vec4<u32>;
    switch chunk {
        case 0u: {
            r = heap0[local];
        }
        case 1u: {
            r = heap1[local];
        }
        case 2u: {
            r = heap2[local];
        }
        default: {
            r = heap3[local];
        }
    }
    return r;
}

// One word, read as one: indexing the vec4 through the binding loads that word alone, where
// indexing a loaded vec4 (scene_vec4(word)[c]) had lavapipe gather all four, lane by lane.
fn scene_word(word: u32) -> u32 {
    let v = word >> 2u;
    let c = word & 3u;
    if HEAP_CHUNKS == 1u {
        return heap0[v][c];
    }
    let local = v & ((1u << (HEAP_SHIFT - 2u)) - 1u);
    let chunk = v >> (HEAP_SHIFT - 2u);
    var r: u32;
    switch chunk {
        case 0u: {
            r = heap0[local][c];
        }
        case 1u: {
            r = heap1[local][c];
        }
        case 2u: {
            r = heap2[local][c];
        }
        default: {
            r = heap3[local][c];
        }
    }
    return r;
}

fn scene_vec4f(word: u32) -> vec4<f32> {
    return bitcast<vec4<f32>>(scene_vec4(word));
}

fn scene_cell_start(i: u32) -> u32 {
    return scene_word(grid.cell_start_base + i);
}

// grid::hash_cell, murmur3's 32-bit finaliser.
fn scene_hash_cell(key: u32) -> u32 {
    var k = key;
    k ^= k >> 16u;
    k *= 0x85ebca6bu;
    k ^= k >> 13u;
    k *= 0xc2b2ae35u;
    return k ^ (k >> 16u);
}

// The range of `prim_ids` cell `index` lists, as (first, last, truncated): Grid::cell for both
// storages. The hashed lookup is HashedCells::lookup: linear probing, at most hash_max_probe
// slots, an empty slot ends the search early; its iterations are added to `spent` (the host
// keeps hash_max_probe far below the budget's headroom); z is 1 when the driver cut the probe
// loop short.
fn scene_cell_range(index: u32, spent: ptr<function, u32>) -> vec3<u32> {
    if !HASHED {
        return vec3<u32>(scene_cell_start(index), scene_cell_start(index + 1u), 0u);
    }
    var range = vec3<u32>(0u, 0u, 0u);
    var slot = scene_hash_cell(index) & grid.hash_mask;
    var searching = true;
    var p = 0u;
    for (; searching && p < grid.hash_max_probe; p++) {
        let w = grid.hash_slots_base + 3u * slot;
        let key = scene_word(w);
        if key == index {
            let start = scene_word(w + 1u);
            range = vec3<u32>(start, start + scene_word(w + 2u), 0u);
        }
        searching = key != index && key != EMPTY_KEY;
        slot = (slot + 1u) & grid.hash_mask;
    }
    *spent += p;
    range.z = u32(searching && p < grid.hash_max_probe);
    return range;
}

fn scene_prim_id(k: u32) -> u32 {
    return scene_word(grid.prim_ids_base + k);
}

// The corners of triangle `id`: pre-gathered (layout::GpuTriangle, 12 words per triangle, one
// read) or, with INDEXED_TRIANGLES, an index triple and three vertex reads (about half the
// memory; see GpuOptions::indexed_triangles for what each costs).
override INDEXED_TRIANGLES: bool = false;

fn scene_triangle(id: u32) -> GpuTriangle {
    if INDEXED_TRIANGLES {
        let ix = scene_vec4(grid.triangles_base + 4u * id);
        let p = grid.positions_base;
        return GpuTriangle(scene_vec4f(p + 4u * ix.x), scene_vec4f(p + 4u * ix.y), scene_vec4f(p + 4u * ix.z));
    }
    let w = grid.triangles_base + 12u * id;
    return GpuTriangle(scene_vec4f(w), scene_vec4f(w + 4u), scene_vec4f(w + 8u));
}

// Per-corner vertex normals, laid out like the triangles.
fn scene_normals(id: u32) -> GpuTriangle {
    let w = grid.normals_base + 12u * id;
    return GpuTriangle(scene_vec4f(w), scene_vec4f(w + 4u), scene_vec4f(w + 8u));
}

// Twin of layout::GpuMaterial: 24 words.
fn scene_material(index: u32) -> GpuMaterial {
    let w = grid.materials_base + 24u * index;
    let t = scene_vec4(w + 8u);
    let pad = scene_vec4(w + 12u);
    return GpuMaterial(
        scene_vec4f(w),
        scene_vec4f(w + 4u),
        bitcast<f32>(t.x),
        bitcast<f32>(t.y),
        t.z,
        t.w,
        pad.x,
        pad.y,
        pad.z,
        pad.w,
        scene_vec4f(w + 16u),
        scene_vec4f(w + 20u),
    );
}

// The material of triangle `prim`, and its index.
fn scene_material_index(prim: u32) -> u32 {
    return scene_word(grid.triangle_materials_base + prim);
}

fn scene_material_of(prim: u32) -> GpuMaterial {
    return scene_material(scene_material_index(prim));
}

// Twin of layout::GpuLight: 16 words.
fn scene_light(i: u32) -> GpuLight {
    let w = grid.lights_base + 16u * i;
    let tail = scene_vec4(w + 12u);
    return GpuLight(
        scene_vec4f(w),
        scene_vec4f(w + 4u),
        scene_vec4f(w + 8u),
        tail.x,
        bitcast<f32>(tail.y),
        bitcast<f32>(tail.z),
        tail.w,
    );
}
