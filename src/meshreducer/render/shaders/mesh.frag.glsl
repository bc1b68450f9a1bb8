#version 330 core
// WIREFRAME is #defined for the program with wire.geom.glsl: the fragment knows its barycentric
// coordinates and draws the triangle's edges (u_lines_only: nothing else).

const int SURFACE_COLOUR = 0;   // untextured material: its Kd
const int SURFACE_TEXTURE = 1;  // sampled texture
const int SURFACE_CHECKER = 2;  // the material names a texture that was not found

uniform int u_surface;
uniform vec3 u_color;
uniform sampler2D u_texture;

in Vertex {
    vec3 normal;  // view space
    vec2 uv;
} v;

#ifdef WIREFRAME
noperspective in vec3 v_bary;
uniform bool u_lines_only;
uniform vec3 u_line_color;
const float LINE_WIDTH = 1.5;  // pixels
#endif

out vec4 f_color;

vec3 shaded_surface() {
    vec3 base = u_color;
    if (u_surface == SURFACE_TEXTURE) {
        base = texture(u_texture, v.uv).rgb;
    } else if (u_surface == SURFACE_CHECKER) {
        vec2 cell = floor(v.uv * 8.0);
        base = mod(cell.x + cell.y, 2.0) < 1.0 ? vec3(1.0, 0.0, 1.0) : vec3(0.1, 0.1, 0.1);
    }
    // Headlight from just above and left of the eye; abs() lights back faces too (two-sided).
    float len = length(v.normal);
    float diffuse = len > 1e-8 ? abs(dot(v.normal / len, normalize(vec3(-0.3, 0.4, 1.0)))) : 1.0;
    return base * (0.3 + 0.7 * diffuse);
}

void main() {
#ifdef WIREFRAME
    // 1 on an edge, fading to 0 LINE_WIDTH pixels inside the triangle.
    vec3 from_edge = smoothstep(vec3(0.0), LINE_WIDTH * fwidth(v_bary), v_bary);
    float edge = 1.0 - min(min(from_edge.x, from_edge.y), from_edge.z);
    if (u_lines_only) {
        if (edge < 0.5) {
            discard;
        }
        f_color = vec4(u_line_color, 1.0);
        return;
    }
    f_color = vec4(mix(shaded_surface(), u_line_color, edge), 1.0);
#else
    f_color = vec4(shaded_surface(), 1.0);
#endif
}
