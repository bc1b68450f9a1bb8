#version 330 core
// Gives each fragment its barycentric coordinates in its triangle, so the fragment shader draws the
// triangle's edges in the same pass as its surface: no second line pass, hence no z-fighting.

layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;

in Vertex {
    vec3 normal;
    vec2 uv;
} v_in[];

out Vertex {
    vec3 normal;
    vec2 uv;
} v_out;
noperspective out vec3 v_bary;  // screen-space, so lines keep one width in pixels

void main() {
    for (int i = 0; i < 3; ++i) {
        gl_Position = gl_in[i].gl_Position;
        v_out.normal = v_in[i].normal;
        v_out.uv = v_in[i].uv;
        v_bary = vec3(i == 0, i == 1, i == 2);
        EmitVertex();
    }
    EndPrimitive();
}
