// Every construct of the spec's "what real Shadertoy code uses" list — ünïcödé	and tabs in comments
#define PI 3.14159265
#define ROT(a) mat2(cos(a), sin(a), -sin(a), cos(a))
#ifdef GL_ES
#define PRECISE 1
#endif
#if HW_PERFORMANCE == 0
#define STEPS 16
#else
#define STEPS 48
#endif

const float EPS = 0.001;
const vec3 SKY = vec3(0.5, 0.7, 1.0);
float gCounter = 0.0;               // global mutable

struct Ray { vec3 o; vec3 d; };
struct Hit { float t; int id; };

float len(vec2 v) { return length(v); }
float len(Ray r) { return length(r.d); }   // overloading on a struct type

mat3 rotY(float a) { float c = cos(a), s = sin(a); return mat3(c, 0, -s, 0, 1, 0, s, 0, c); }

float map(vec3 p) {
    p.xz *= ROT(0.3 * iTime);            // swizzle compound assignment with a mat2
    vec3 q = rotY(0.2) * p;
    float box = length(max(abs(q) - vec3(0.5), 0.0));
    float ball = length(p - vec3(0.0, 0.5 + 0.1 * sin(iTime), 0.0)) - 0.6;
    return min(box, ball);
}

Hit march(Ray r) {
    float t = 0.;
    int i = 0;
    for (; i++ < STEPS;) {                 // ++ inside the condition, empty init
        float d = map(r.o + t * r.d);
        if (d < EPS) return Hit(t, 1);
        t += d;
        if (t > 20.0) break;
    }
    return Hit(t, 0);
}

void mainImage(out vec4 O, vec2 U) {       // other names, no `in`
    O += vec4(0.0);                        // reading an out parameter before writing it
    vec2 uv = (U - .5 * iResolution.xy) / iResolution.y;
    vec2 m = iMouse.xy / iResolution.xy;
    uv *= mat2(vec4(1, 0, 0, 1));          // mat2 from a vec4, int literals
    Ray r = Ray(vec3(0, 0.5, -3), normalize(vec3(uv, 1)));
    Hit h = march(r);
    vec3 col = SKY - 0.3 * uv.y;
    if (h.id == 1) {
        vec3 p = r.o + h.t * r.d;
        col = vec3(0.8, 0.4, 0.2) * (0.5 + 0.5 * smoothstep(-1.0, 1.0, p.y));
    } else {
        float a = atan(uv.y, uv.x), b = atan(uv.y / (abs(uv.x) + 1.0));
        col += 0.05 * vec3(fract(a / PI * 4.0), floor(mod(b * 10.0, 3.0)) / 3.0, 0.0);
    }
    int k = int(floor(U.x)) % 7;
    for (float f = 0.0, g = 1.0; f < 1.0; f += .25, g *= 0.5) {   // comma in the for header
        if (f == 0.5) continue;
        gCounter += g;
    }
    col *= 0.9 + 0.1 * tanh(gCounter) + 0.0 * round(m.x) + 0.01 * float(k);
    col = k > 3 ? col : col * 0.98;
    O = vec4(col, 1);
}
