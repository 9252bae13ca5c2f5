/* Prints the size of every struct of stdgen.h and the offset and size of each of its fields, one per line
 * ("stdgen_layer_view 96", "stdgen_layer_view.positions 24", "stdgen_layer_view.positions.size 8"), as
 * the C compiler lays them out.
 * Test.cs compares them with Marshal.SizeOf / Marshal.OffsetOf of the C# declarations, both ways:
 * a field missing on either side fails too. */
#include "stdgen.h"

#include <stddef.h>
#include <stdio.h>

#define S(T) printf(#T " %zu\n", sizeof(T))
#define F(T, f) printf(#T "." #f " %zu\n" #T "." #f ".size %zu\n", offsetof(T, f), sizeof(((T *)0)->f))

int main(void) {
    S(stdgen_context_desc);
    F(stdgen_context_desc, struct_size); F(stdgen_context_desc, abi_version);
    F(stdgen_context_desc, device_index); F(stdgen_context_desc, flags);

    S(stdgen_device_info);
    F(stdgen_device_info, struct_size); F(stdgen_device_info, index); F(stdgen_device_info, device_type);
    F(stdgen_device_info, usable); F(stdgen_device_info, subgroup_size); F(stdgen_device_info, reserved);
    F(stdgen_device_info, device_local_bytes); F(stdgen_device_info, max_storage_buffer_range);
    F(stdgen_device_info, name);

    S(stdgen_generate_desc);
    F(stdgen_generate_desc, struct_size); F(stdgen_generate_desc, grid_x); F(stdgen_generate_desc, grid_y);
    F(stdgen_generate_desc, grid_z); F(stdgen_generate_desc, layers); F(stdgen_generate_desc, flags);
    F(stdgen_generate_desc, memory_budget); F(stdgen_generate_desc, progress);
    F(stdgen_generate_desc, progress_user_data); F(stdgen_generate_desc, triangles);
    F(stdgen_generate_desc, min_island_voxels); F(stdgen_generate_desc, texture_size);
    F(stdgen_generate_desc, texture_gutter); F(stdgen_generate_desc, lod_count);
    F(stdgen_generate_desc, lod_ratios); F(stdgen_generate_desc, reserved_lod);

    S(stdgen_buffer);
    F(stdgen_buffer, data); F(stdgen_buffer, size); F(stdgen_buffer, stride); F(stdgen_buffer, reserved);

    S(stdgen_copy_desc);
    F(stdgen_copy_desc, struct_size); F(stdgen_copy_desc, frame); F(stdgen_copy_desc, winding);
    F(stdgen_copy_desc, index_format); F(stdgen_copy_desc, color_format); F(stdgen_copy_desc, uv_format);
    F(stdgen_copy_desc, positions); F(stdgen_copy_desc, normals); F(stdgen_copy_desc, colors);
    F(stdgen_copy_desc, uvs); F(stdgen_copy_desc, tangents); F(stdgen_copy_desc, indices);
    F(stdgen_copy_desc, lod); F(stdgen_copy_desc, reserved);

    S(stdgen_lod_view);
    F(stdgen_lod_view, struct_size); F(stdgen_lod_view, lod); F(stdgen_lod_view, index_count);
    F(stdgen_lod_view, triangle_count); F(stdgen_lod_view, indices); F(stdgen_lod_view, error);
    F(stdgen_lod_view, screen_coverage); F(stdgen_lod_view, ratio); F(stdgen_lod_view, reserved);

    S(stdgen_copy_sizes);
    F(stdgen_copy_sizes, struct_size); F(stdgen_copy_sizes, vertex_count); F(stdgen_copy_sizes, index_count);
    F(stdgen_copy_sizes, index_size); F(stdgen_copy_sizes, has_uvs); F(stdgen_copy_sizes, has_tangents);
    F(stdgen_copy_sizes, positions_bytes); F(stdgen_copy_sizes, normals_bytes);
    F(stdgen_copy_sizes, colors_bytes); F(stdgen_copy_sizes, uvs_bytes); F(stdgen_copy_sizes, tangents_bytes);
    F(stdgen_copy_sizes, indices_bytes);

    S(stdgen_image);
    F(stdgen_image, struct_size); F(stdgen_image, format); F(stdgen_image, pixels); F(stdgen_image, width);
    F(stdgen_image, height); F(stdgen_image, row_stride); F(stdgen_image, reserved);

    S(stdgen_diffusion_desc);
    F(stdgen_diffusion_desc, struct_size); F(stdgen_diffusion_desc, kind); F(stdgen_diffusion_desc, path);
    F(stdgen_diffusion_desc, flags); F(stdgen_diffusion_desc, reserved);

    S(stdgen_picture_desc);
    F(stdgen_picture_desc, struct_size); F(stdgen_picture_desc, steps); F(stdgen_picture_desc, seed);
    F(stdgen_picture_desc, canonicalize_guidance); F(stdgen_picture_desc, multiview_guidance);
    F(stdgen_picture_desc, canonicalize_height); F(stdgen_picture_desc, canonicalize_width);
    F(stdgen_picture_desc, multiview_height); F(stdgen_picture_desc, multiview_width);

    S(stdgen_job_progress);
    F(stdgen_job_progress, struct_size); F(stdgen_job_progress, state); F(stdgen_job_progress, stage);
    F(stdgen_job_progress, fraction); F(stdgen_job_progress, status); F(stdgen_job_progress, reserved);

    S(stdgen_model_desc);
    F(stdgen_model_desc, struct_size); F(stdgen_model_desc, path); F(stdgen_model_desc, face_path);

    S(stdgen_layer_view);
    F(stdgen_layer_view, struct_size); F(stdgen_layer_view, semantic); F(stdgen_layer_view, name);
    F(stdgen_layer_view, vertex_count); F(stdgen_layer_view, index_count); F(stdgen_layer_view, positions);
    F(stdgen_layer_view, normals); F(stdgen_layer_view, colors); F(stdgen_layer_view, indices);
    F(stdgen_layer_view, bounds_min); F(stdgen_layer_view, bounds_max); F(stdgen_layer_view, empty);
    F(stdgen_layer_view, has_uvs); F(stdgen_layer_view, uvs); F(stdgen_layer_view, tangents);
    F(stdgen_layer_view, weld); F(stdgen_layer_view, has_textures); F(stdgen_layer_view, base_color_texture);
    F(stdgen_layer_view, normal_texture); F(stdgen_layer_view, reserved);

    S(stdgen_texture_view);
    F(stdgen_texture_view, struct_size); F(stdgen_texture_view, width); F(stdgen_texture_view, height);
    F(stdgen_texture_view, row_stride); F(stdgen_texture_view, format); F(stdgen_texture_view, color_space);
    F(stdgen_texture_view, kind); F(stdgen_texture_view, layer); F(stdgen_texture_view, pixels);

    S(stdgen_face_input);
    F(stdgen_face_input, struct_size); F(stdgen_face_input, width); F(stdgen_face_input, height);
    F(stdgen_face_input, crop_row_stride); F(stdgen_face_input, crop); F(stdgen_face_input, classes_row_stride);
    F(stdgen_face_input, crop_x); F(stdgen_face_input, classes); F(stdgen_face_input, crop_y);
    F(stdgen_face_input, texture_size); F(stdgen_face_input, crop_to_uv); F(stdgen_face_input, eyes_found);
    F(stdgen_face_input, reserved);

    S(stdgen_face_layers_desc);
    F(stdgen_face_layers_desc, struct_size); F(stdgen_face_layers_desc, reserved); F(stdgen_face_layers_desc, brow_lash);
    F(stdgen_face_layers_desc, base_skin); F(stdgen_face_layers_desc, iris);

    S(stdgen_vulkan_device);
    F(stdgen_vulkan_device, struct_size); F(stdgen_vulkan_device, flags); F(stdgen_vulkan_device, instance);
    F(stdgen_vulkan_device, physical_device); F(stdgen_vulkan_device, device);
    F(stdgen_vulkan_device, get_instance_proc_addr); F(stdgen_vulkan_device, api_version);
    F(stdgen_vulkan_device, queue_family_index); F(stdgen_vulkan_device, queue_index);
    F(stdgen_vulkan_device, reserved); F(stdgen_vulkan_device, queue_lock); F(stdgen_vulkan_device, queue_unlock);
    F(stdgen_vulkan_device, queue_lock_user_data);

    S(stdgen_vk_layer_buffer);
    F(stdgen_vk_layer_buffer, struct_size); F(stdgen_vk_layer_buffer, vertex_count);
    F(stdgen_vk_layer_buffer, index_count); F(stdgen_vk_layer_buffer, reserved); F(stdgen_vk_layer_buffer, buffer);
    F(stdgen_vk_layer_buffer, memory); F(stdgen_vk_layer_buffer, size); F(stdgen_vk_layer_buffer, positions_offset);
    F(stdgen_vk_layer_buffer, normals_offset); F(stdgen_vk_layer_buffer, colors_offset);
    F(stdgen_vk_layer_buffer, uvs_offset); F(stdgen_vk_layer_buffer, tangents_offset);
    F(stdgen_vk_layer_buffer, indices_offset);

    S(stdgen_vk_image);
    F(stdgen_vk_image, struct_size); F(stdgen_vk_image, width); F(stdgen_vk_image, height);
    F(stdgen_vk_image, format); F(stdgen_vk_image, image); F(stdgen_vk_image, memory);
    F(stdgen_vk_image, layout); F(stdgen_vk_image, reserved);

    /* The minimum sizes the C# side declares as constants. */
    printf("STDGEN_CONTEXT_DESC_SIZE_V2 %d\nSTDGEN_DEVICE_INFO_SIZE_V2 %d\nSTDGEN_GENERATE_DESC_SIZE_V2 %d\n"
           "STDGEN_MODEL_DESC_SIZE_V2 %d\nSTDGEN_IMAGE_SIZE_V2 %d\nSTDGEN_LAYER_VIEW_SIZE_V2 %d\n"
           "STDGEN_JOB_PROGRESS_SIZE_V2 %d\nSTDGEN_COPY_DESC_SIZE_V2 %d\nSTDGEN_COPY_SIZES_SIZE_V2 %d\n"
           "STDGEN_TEXTURE_VIEW_SIZE_V2 %d\nSTDGEN_FACE_INPUT_SIZE_V2 %d\nSTDGEN_FACE_LAYERS_DESC_SIZE_V2 %d\n"
           "STDGEN_LOD_VIEW_SIZE_V2 %d\nSTDGEN_VULKAN_DEVICE_SIZE_V2 %d\nSTDGEN_VK_LAYER_BUFFER_SIZE_V2 %d\n"
           "STDGEN_VK_IMAGE_SIZE_V2 %d\nSTDGEN_DIFFUSION_DESC_SIZE_V2 %d\nSTDGEN_PICTURE_DESC_SIZE_V2 %d\n"
           "STDGEN_ABI_VERSION %d\n",
           STDGEN_CONTEXT_DESC_SIZE_V2, STDGEN_DEVICE_INFO_SIZE_V2, STDGEN_GENERATE_DESC_SIZE_V2,
           STDGEN_MODEL_DESC_SIZE_V2, STDGEN_IMAGE_SIZE_V2, STDGEN_LAYER_VIEW_SIZE_V2,
           STDGEN_JOB_PROGRESS_SIZE_V2, STDGEN_COPY_DESC_SIZE_V2, STDGEN_COPY_SIZES_SIZE_V2,
           STDGEN_TEXTURE_VIEW_SIZE_V2, STDGEN_FACE_INPUT_SIZE_V2, STDGEN_FACE_LAYERS_DESC_SIZE_V2,
           STDGEN_LOD_VIEW_SIZE_V2, STDGEN_VULKAN_DEVICE_SIZE_V2, STDGEN_VK_LAYER_BUFFER_SIZE_V2,
           STDGEN_VK_IMAGE_SIZE_V2, STDGEN_DIFFUSION_DESC_SIZE_V2, STDGEN_PICTURE_DESC_SIZE_V2,
           STDGEN_ABI_VERSION);
    return 0;
}
