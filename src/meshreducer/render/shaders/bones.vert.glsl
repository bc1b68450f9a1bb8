#version 330 core
// The skeleton overlay: one line per (parent, child); the ends are bone origins in the reference pose,
// moved by the same skinning block as the mesh, or taken from explicit world matrices (no per-frame
// vertex upload either way).

layout(std140) uniform Bones {
    mat4 bones[MAX_BONES];
};
layout(std140) uniform BoneWorld {
    mat4 world[MAX_BONES];
};

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform bool u_use_world;
uniform bool u_static;  // CPU-skinned fallback: in_position is already posed

in vec3 in_position;
in int in_bone;

void main() {
    vec4 p = vec4(in_position, 1.0);
    if (u_use_world) {
        p = vec4(world[in_bone][3].xyz, 1.0);
    } else if (!u_static) {
        p = bones[in_bone] * p;
    }
    gl_Position = u_projection * (u_model_view * p);
}
