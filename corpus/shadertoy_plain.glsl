// shadertoy_plain.glsl: a plain Shadertoy shader with no `param` at all.
//
// The front end must accept it as-is (`adelta render shadertoy_plain.glsl`
// renders it; spec section 1: a shader with no param is a valid .adsl file).
// It exercises: iTime, iResolution.xy, object-like and function-like
// #define, a global const, a struct with its constructor and field access,
// function overloading (also on a struct type), mat2 (built by a macro,
// `*=` on a vec2), floor/fract/mod, sin/cos/dot/hash, smoothstep, mix,
// `?:`, a `for` loop with `i++` and `break`, `+=` / `*=` on vectors,
// swizzles. No textures.
//
// Models: a slowly rotating grid of tinted cells with eight coloured discs
// orbiting the centre (the first disc that covers a pixel is drawn, with a
// soft edge) and a warm glow in the middle. Any resolution; 640x360 is a
// typical Shadertoy view. At iTime = 0 (adelta's default) it is a still.

#define PI 3.14159265
#define N_BLOBS 8
#define ROT(a) mat2(cos(a), sin(a), -sin(a), cos(a))

const float CELL = 0.25;

struct Blob {
    vec2 center;
    float radius;
    vec3 color;
};

// Overloads: distance to a point, signed distance to a blob.
float dist(vec2 p, vec2 c) { return length(p - c); }
float dist(vec2 p, Blob b) { return length(p - b.center) - b.radius; }

// Overloads: a cosine palette on a scalar, and per grid cell.
vec3 palette(float t) {
    return 0.5 + 0.5 * cos(2.0 * PI * (t + vec3(0.0, 0.33, 0.67)));
}
vec3 palette(vec2 cell) {
    return palette(fract(0.37 * cell.x + 0.61 * cell.y));
}

float hash(vec2 p) {
    return fract(sin(dot(p, vec2(127.1, 311.7))) * 43758.5453);
}

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (2.0 * fragCoord - iResolution.xy) / iResolution.y;
    uv *= ROT(0.1 * iTime);

    // background: a checker of tinted cells
    vec2 cell = floor(uv / CELL);
    vec2 local = fract(uv / CELL) - 0.5;
    vec3 col = 0.15 + 0.1 * palette(cell);
    col *= mod(cell.x + cell.y, 2.0) < 0.5 ? 1.0 : 0.8;
    col *= 1.0 - 0.3 * dot(local, local);

    // orbiting blobs: draw the first one that covers the pixel
    for (int i = 0; i < N_BLOBS; i++) {
        float fi = float(i);
        float a = 2.0 * PI * fi / float(N_BLOBS) + iTime;
        Blob b = Blob(0.6 * vec2(cos(a), sin(a)),
                      0.12 + 0.04 * hash(vec2(fi, 1.0)),
                      palette(fi / float(N_BLOBS)));
        float d = dist(uv, b);
        if (d < 0.0) {
            col = mix(col, b.color, smoothstep(0.0, 0.02, -d));
            break;
        }
    }

    // soft glow at the centre
    float g = 1.0 - smoothstep(0.0, 0.5, dist(uv, vec2(0.0, 0.0)));
    col += 0.3 * g * vec3(1.0, 0.8, 0.5);
    fragColor = vec4(col, 1.0);
}
