// cloudloop-gpu: the renderer's RGBA8 image (sRGB codes) drawn over a whole render target with
// linear filtering (one triangle covering the viewport).
@group(0) @binding(0) var image: texture_2d<f32>;
@group(0) @binding(1) var lin: sampler;
struct V { @builtin(position) pos: vec4<f32>, @location(0) uv: vec2<f32> };
@vertex fn vs(@builtin(vertex_index) i: u32) -> V {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var v: V;
    v.pos = vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0);
    v.uv = uv;
    return v;
}
// The image holds sRGB codes: written as is to a plain target ...
@fragment fn fs_plain(v: V) -> @location(0) vec4<f32> {
    return textureSample(image, lin, v.uv);
}
// ... and decoded first for an sRGB target (which encodes again).
@fragment fn fs_srgb(v: V) -> @location(0) vec4<f32> {
    let c = textureSample(image, lin, v.uv).rgb;
    let lo = c / 12.92;
    let hi = pow((c + vec3<f32>(0.055)) / 1.055, vec3<f32>(2.4));
    return vec4<f32>(select(hi, lo, c <= vec3<f32>(0.04045)), 1.0);
}
