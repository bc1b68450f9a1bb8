#version 330 core
// MAX_BONES is #defined by the renderer before compiling (128 unless a skeleton needs more).

layout(std140) uniform Bones {
    mat4 bones[MAX_BONES];  // skinning matrices: pose world x inverse reference world
};

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform bool u_skinned;

in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in ivec4 in_bone_ids;
in vec4 in_bone_weights;

out Vertex {
    vec3 normal;  // view space
    vec2 uv;
} v;

void main() {
    vec4 p = vec4(in_position, 1.0);
    vec3 n = in_normal;
    if (u_skinned) {
        mat4 skin = in_bone_weights.x * bones[in_bone_ids.x] + in_bone_weights.y * bones[in_bone_ids.y]
                  + in_bone_weights.z * bones[in_bone_ids.z] + in_bone_weights.w * bones[in_bone_ids.w];
        p = skin * p;
        n = mat3(skin) * n;  // bones are rigid: no inverse transpose needed
    }
    v.normal = mat3(u_model_view) * n;
    v.uv = in_uv;
    gl_Position = u_projection * (u_model_view * p);
}
