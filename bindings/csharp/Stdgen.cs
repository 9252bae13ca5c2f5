// C# bindings of stdgen's C library (libstdgen.so, ABI 2): P/Invoke declarations of include/stdgen.h,
// SafeHandles for its five handles, and a small managed layer on top (Context, Model, DiffusionModel,
// Job, Result).
//
// The one source of these bindings: bindings/unity/com.stdgen.sdk/Runtime/Stdgen.cs is a copy that
// bindings/sync-unity.sh writes and bindings/run.sh checks. Kept to the C# subset Mono's mcs compiles
// (no unsafe code, so Unity needs no "allow unsafe"). The native structs keep the C field names so
// bindings/csharp/tests/Test.cs can compare every field offset and struct size with what a C compiler
// gives (tests/layout.c).
using System;
using System.Runtime.InteropServices;
using System.Text;

namespace Stdgen
{
    /// <summary>Raw declarations of stdgen.h. Prefer the managed classes below.</summary>
    public static class Native
    {
        /// <summary>libstdgen.so (Linux), stdgen.dll (Windows): found by the runtime's usual search
        /// (LD_LIBRARY_PATH, or Unity's Plugins/x86_64).</summary>
        public const string Library = "stdgen";

        public const uint STDGEN_ABI_VERSION = 2;
        public const uint STDGEN_CONTEXT_DESC_SIZE_V2 = 16;
        public const uint STDGEN_DEVICE_INFO_SIZE_V2 = 296;
        public const uint STDGEN_GENERATE_DESC_SIZE_V2 = 48;
        public const uint STDGEN_MODEL_DESC_SIZE_V2 = 24;
        public const uint STDGEN_IMAGE_SIZE_V2 = 32;
        public const uint STDGEN_LAYER_VIEW_SIZE_V2 = 96;
        public const uint STDGEN_JOB_PROGRESS_SIZE_V2 = 24;
        public const uint STDGEN_COPY_DESC_SIZE_V2 = 168;
        public const uint STDGEN_COPY_SIZES_SIZE_V2 = 72;
        public const uint STDGEN_DIFFUSION_DESC_SIZE_V2 = 24;
        public const uint STDGEN_PICTURE_DESC_SIZE_V2 = 40;

        public const uint STDGEN_CONTEXT_VALIDATION = 1;
        public const uint STDGEN_GENERATE_DENSE = 1;
        public const uint STDGEN_GENERATE_KEEP_ISLANDS = 2;
        public const uint STDGEN_GENERATE_NO_TEXTURES = 4;
        public const uint STDGEN_TRIANGLES_GAME = 0xFFFFFFFF;
        public const uint STDGEN_LAYER_BODY = 1 << 2;
        public const uint STDGEN_LAYER_CLOTH = 1 << 3;
        public const uint STDGEN_LAYER_HAIR = 1 << 4;
        public const uint STDGEN_TEXTURE_VIEW_SIZE_V2 = 40;
        public const uint STDGEN_LOD_VIEW_SIZE_V2 = 40;
        public const uint STDGEN_MAX_LODS = 8;
        public const uint STDGEN_VULKAN_DEVICE_SIZE_V2 = 80;
        public const uint STDGEN_VK_LAYER_BUFFER_SIZE_V2 = 88;
        public const uint STDGEN_VK_IMAGE_SIZE_V2 = 40;
        public const uint STDGEN_VULKAN_DEBUG_UTILS = 1;
        public const uint STDGEN_NO_TEXTURE = 0xFFFFFFFF;
        public const uint STDGEN_TEXTURE_FORMAT_RGBA8 = 1;
        public const uint STDGEN_TEXTURE_FORMAT_R8 = 2;
        public const uint STDGEN_COLOR_SPACE_SRGB = 1;
        public const uint STDGEN_COLOR_SPACE_LINEAR = 2;
        public const uint STDGEN_TEXTURE_BASE_COLOR = 1;
        public const uint STDGEN_TEXTURE_NORMAL = 2;
        public const uint STDGEN_TEXTURE_IRIS = 3;
        public const uint STDGEN_TEXTURE_BROW_LASH = 4;
        public const uint STDGEN_TEXTURE_EYE_MASK = 5;
        public const uint STDGEN_FACE_INPUT_SIZE_V2 = 80;
        public const uint STDGEN_FACE_LAYERS_DESC_SIZE_V2 = 32;
        public const uint STDGEN_WAIT_FOREVER = 0xFFFFFFFF;
        public const uint STDGEN_PIXEL_RGBA8 = 1;
        public const uint STDGEN_PIXEL_RGB8 = 2;
        public const uint STDGEN_DIFFUSION_MULTIVIEW = 1;
        public const uint STDGEN_DIFFUSION_CANONICALIZE = 2;
        public const uint STDGEN_DIFFUSION_HALF = 1;
        public const uint STDGEN_DIFFUSION_FLOAT32 = 2;
        public const uint STDGEN_PICTURE_APOSE = 0;
        public const uint STDGEN_PICTURE_NORMAL = 1;
        public const uint STDGEN_PICTURE_COLOR = 2;
        public const uint STDGEN_STAGE_NETWORK = 1;
        public const uint STDGEN_STAGE_PROPOSAL = 2;
        public const uint STDGEN_STAGE_FIELD = 3;
        public const uint STDGEN_STAGE_EXTRACT = 4;
        public const uint STDGEN_STAGE_CANONICALIZE = 5;
        public const uint STDGEN_STAGE_MULTIVIEW = 6;

        public const uint STDGEN_STATUS_OK = 0;
        public const uint STDGEN_STATUS_INVALID_ARGUMENT = 100;
        public const uint STDGEN_STATUS_CANCELLED = 500;
        public const uint STDGEN_STATUS_TIMEOUT = 501;
        public const uint STDGEN_STATUS_NOT_READY = 502;
        public const uint STDGEN_STATUS_INTERNAL = 900;

        [UnmanagedFunctionPointer(CallingConvention.Cdecl)]
        public delegate void LogFn(IntPtr userData, uint level, IntPtr message);

        [UnmanagedFunctionPointer(CallingConvention.Cdecl)]
        public delegate int ProgressFn(IntPtr userData, uint stage, float fraction);

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_context_desc
        {
            public uint struct_size;
            public uint abi_version;
            public int device_index;
            public uint flags;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_device_info
        {
            public uint struct_size;
            public uint index;
            public uint device_type;
            public uint usable;
            public uint subgroup_size;
            public uint reserved;
            public ulong device_local_bytes;
            public ulong max_storage_buffer_range;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = 256)]
            public byte[] name;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_generate_desc
        {
            public uint struct_size;
            public uint grid_x;
            public uint grid_y;
            public uint grid_z;
            public uint layers;
            public uint flags;
            public ulong memory_budget;
            /// <summary>A ProgressFn from Marshal.GetFunctionPointerForDelegate (keep the delegate alive).</summary>
            public IntPtr progress;
            public IntPtr progress_user_data;
            // Appended in ABI 2.1 (an older library reads only the first STDGEN_GENERATE_DESC_SIZE_V2 bytes).
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = 5)]
            public uint[] triangles;
            public float min_island_voxels;
            public uint texture_size;
            public uint texture_gutter;
            // Appended with levels of detail.
            public uint lod_count;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = 8)]
            public float[] lod_ratios;
            public uint reserved_lod;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_buffer
        {
            public IntPtr data;
            public ulong size;
            public uint stride;
            public uint reserved;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_copy_desc
        {
            public uint struct_size;
            public uint frame;
            public uint winding;
            public uint index_format;
            public uint color_format;
            public uint uv_format;
            public stdgen_buffer positions;
            public stdgen_buffer normals;
            public stdgen_buffer colors;
            public stdgen_buffer uvs;
            public stdgen_buffer tangents;
            public stdgen_buffer indices;
            // Appended with levels of detail: the level whose indices `indices` receives (0 = the layer's own).
            public uint lod;
            public uint reserved;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_lod_view
        {
            public uint struct_size;
            public uint lod;
            public uint index_count;
            public uint triangle_count;
            public IntPtr indices;
            public float error;
            public float screen_coverage;
            public float ratio;
            public uint reserved;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_copy_sizes
        {
            public uint struct_size;
            public uint vertex_count;
            public uint index_count;
            public uint index_size;
            public uint has_uvs;
            public uint has_tangents;
            public ulong positions_bytes;
            public ulong normals_bytes;
            public ulong colors_bytes;
            public ulong uvs_bytes;
            public ulong tangents_bytes;
            public ulong indices_bytes;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_image
        {
            public uint struct_size;
            public uint format;
            public IntPtr pixels;
            public uint width;
            public uint height;
            public uint row_stride;
            public uint reserved;
        }

        /// <summary>How to load a diffusion pipeline (stdgen_diffusion_load).</summary>
        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_diffusion_desc
        {
            public uint struct_size;
            /// <summary>STDGEN_DIFFUSION_MULTIVIEW or STDGEN_DIFFUSION_CANONICALIZE.</summary>
            public uint kind;
            /// <summary>UTF-8, NUL-terminated (see Native.Utf8Alloc): the pipeline folder.</summary>
            public IntPtr path;
            /// <summary>0 (as the folder stores them), STDGEN_DIFFUSION_HALF or STDGEN_DIFFUSION_FLOAT32.</summary>
            public uint flags;
            public uint reserved;
        }

        /// <summary>The sampler settings of a generation from a picture; zeros are the released ones.</summary>
        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_picture_desc
        {
            public uint struct_size;
            public uint steps;
            public ulong seed;
            public float canonicalize_guidance;
            public float multiview_guidance;
            public uint canonicalize_height;
            public uint canonicalize_width;
            public uint multiview_height;
            public uint multiview_width;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_job_progress
        {
            public uint struct_size;
            public uint state;
            public uint stage;
            public float fraction;
            public uint status;
            public uint reserved;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_model_desc
        {
            public uint struct_size;
            /// <summary>UTF-8, NUL-terminated (see Utf8.Alloc).</summary>
            public IntPtr path;
            public IntPtr face_path;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_layer_view
        {
            public uint struct_size;
            public uint semantic;
            public IntPtr name;
            public uint vertex_count;
            public uint index_count;
            public IntPtr positions;
            public IntPtr normals;
            public IntPtr colors;
            public IntPtr indices;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = 3)]
            public float[] bounds_min;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = 3)]
            public float[] bounds_max;
            public uint empty;
            public uint has_uvs;
            public IntPtr uvs;
            // Appended in ABI 2.1: an older library fills only the first 96 bytes (see struct_size on return).
            public IntPtr tangents;
            public IntPtr weld;
            public uint has_textures;
            public uint base_color_texture;
            public uint normal_texture;
            public uint reserved;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_texture_view
        {
            public uint struct_size;
            public uint width;
            public uint height;
            public uint row_stride;
            public uint format;
            public uint color_space;
            public uint kind;
            public uint layer;
            public IntPtr pixels;
        }

        /// <summary>The face crop, its class map and the crop-to-UV transform (stdgen_result_face_input).</summary>
        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_face_input
        {
            public uint struct_size;
            public uint width;
            public uint height;
            public uint crop_row_stride;
            public IntPtr crop;
            public uint classes_row_stride;
            public uint crop_x;
            public IntPtr classes;
            public uint crop_y;
            public uint texture_size;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = 6)] public float[] crop_to_uv;
            public uint eyes_found;
            public uint reserved;
        }

        /// <summary>An external model's face layers (stdgen_result_set_face_layers): pointers to stdgen_image.</summary>
        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_face_layers_desc
        {
            public uint struct_size;
            public uint reserved;
            public IntPtr brow_lash;
            public IntPtr base_skin;
            public IntPtr iris;
        }


        // The engine's Vulkan device (see stdgen.h): dispatchable handles and function pointers as IntPtr.
        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_vulkan_device
        {
            public uint struct_size;
            public uint flags;
            public IntPtr instance;
            public IntPtr physical_device;
            public IntPtr device;
            public IntPtr get_instance_proc_addr;
            public uint api_version;
            public uint queue_family_index;
            public uint queue_index;
            public uint reserved;
            public IntPtr queue_lock;
            public IntPtr queue_unlock;
            public IntPtr queue_lock_user_data;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_vk_layer_buffer
        {
            public uint struct_size;
            public uint vertex_count;
            public uint index_count;
            public uint reserved;
            public ulong buffer;
            public ulong memory;
            public ulong size;
            public ulong positions_offset;
            public ulong normals_offset;
            public ulong colors_offset;
            public ulong uvs_offset;
            public ulong tangents_offset;
            public ulong indices_offset;
        }

        [StructLayout(LayoutKind.Sequential)]
        public struct stdgen_vk_image
        {
            public uint struct_size;
            public uint width;
            public uint height;
            public uint format;
            public ulong image;
            public ulong memory;
            public uint layout;
            public uint reserved;
        }

        [DllImport(Library)] public static extern uint stdgen_version();
        [DllImport(Library)] public static extern uint stdgen_abi_version();
        [DllImport(Library)] public static extern IntPtr stdgen_status_string(uint status);
        [DllImport(Library)] public static extern IntPtr stdgen_last_error_message();
        [DllImport(Library)] public static extern uint stdgen_set_log_callback(LogFn callback, IntPtr userData, uint maxLevel);

        [DllImport(Library)] public static extern uint stdgen_context_create(ref stdgen_context_desc desc, out ContextHandle ctx);
        [DllImport(Library)] public static extern void stdgen_context_destroy(IntPtr ctx);
        [DllImport(Library)] public static extern uint stdgen_context_create_vulkan(ref stdgen_context_desc desc, ref stdgen_vulkan_device vulkan, out ContextHandle ctx);
        [DllImport(Library)] public static extern uint stdgen_result_layer_vk_buffer(ContextHandle ctx, ResultHandle result, uint index, ref stdgen_vk_layer_buffer out_buffer);
        [DllImport(Library)] public static extern uint stdgen_result_texture_vk_image(ContextHandle ctx, ResultHandle result, uint index, ref stdgen_vk_image out_image);
        [DllImport(Library)] public static extern uint stdgen_device_list([In, Out] stdgen_device_info[] infos, uint capacity, out uint count);

        [DllImport(Library)] public static extern uint stdgen_generate_reference(ContextHandle ctx, ref stdgen_generate_desc desc, out ResultHandle result);
        [DllImport(Library)] public static extern uint stdgen_generate_from_images(ContextHandle ctx, ModelHandle model, [In] stdgen_image[] views, uint viewCount, ref stdgen_generate_desc desc, out ResultHandle result);

        [DllImport(Library)] public static extern uint stdgen_model_load(ContextHandle ctx, ref stdgen_model_desc desc, out ModelHandle model);
        [DllImport(Library)] public static extern void stdgen_model_destroy(IntPtr model);

        [DllImport(Library)] public static extern uint stdgen_diffusion_load(ContextHandle ctx, ref stdgen_diffusion_desc desc, out DiffusionHandle pipeline);
        [DllImport(Library)] public static extern void stdgen_diffusion_destroy(IntPtr pipeline);
        /// <summary>`canonicalize` is a raw pointer because it may be NULL (a SafeHandle argument may not):
        /// DiffusionModel's caller holds a reference on the handle for the call (Context.GenerateFromPicture).</summary>
        [DllImport(Library)] public static extern uint stdgen_generate_from_picture(ContextHandle ctx, ModelHandle model, IntPtr canonicalize, DiffusionHandle multiview, ref stdgen_image picture, ref stdgen_picture_desc pictureDesc, ref stdgen_generate_desc desc, out ResultHandle result);
        [DllImport(Library)] public static extern uint stdgen_result_picture_image(ResultHandle result, uint which, uint index, ref stdgen_image image);

        [DllImport(Library)] public static extern uint stdgen_job_submit_reference(ContextHandle ctx, ref stdgen_generate_desc desc, out JobHandle job);
        [DllImport(Library)] public static extern uint stdgen_job_submit_picture(ContextHandle ctx, ModelHandle model, IntPtr canonicalize, DiffusionHandle multiview, ref stdgen_image picture, ref stdgen_picture_desc pictureDesc, ref stdgen_generate_desc desc, out JobHandle job);
        [DllImport(Library)] public static extern uint stdgen_job_submit_images(ContextHandle ctx, ModelHandle model, [In] stdgen_image[] views, uint viewCount, ref stdgen_generate_desc desc, out JobHandle job);
        [DllImport(Library)] public static extern uint stdgen_job_poll(JobHandle job, ref stdgen_job_progress progress);
        [DllImport(Library)] public static extern uint stdgen_job_wait(JobHandle job, uint timeoutMs);
        [DllImport(Library)] public static extern uint stdgen_job_cancel(JobHandle job);
        [DllImport(Library)] public static extern uint stdgen_job_take_result(JobHandle job, out ResultHandle result);
        [DllImport(Library)] public static extern void stdgen_job_destroy(IntPtr job);
        [DllImport(Library)] public static extern void stdgen_job_release(IntPtr job);
        [DllImport(Library)] public static extern uint stdgen_job_threads(out uint count);

        [DllImport(Library)] public static extern uint stdgen_result_layer_count(ResultHandle result, out uint count);
        [DllImport(Library)] public static extern uint stdgen_result_texture_count(ResultHandle result, out uint count);
        [DllImport(Library)] public static extern uint stdgen_result_texture(ResultHandle result, uint index, ref stdgen_texture_view view);
        [DllImport(Library)] public static extern uint stdgen_result_layer(ResultHandle result, uint index, ref stdgen_layer_view view);
        [DllImport(Library)] public static extern uint stdgen_result_layer_copy_bounds(ResultHandle result, uint layer, ref stdgen_copy_desc desc, ref stdgen_copy_sizes sizes);
        [DllImport(Library)] public static extern uint stdgen_result_layer_copy(ResultHandle result, uint layer, ref stdgen_copy_desc desc);
        [DllImport(Library)] public static extern uint stdgen_result_face_input(ResultHandle result, ref stdgen_face_input view);
        [DllImport(Library)] public static extern uint stdgen_result_set_face_layers(ResultHandle result, ref stdgen_face_layers_desc desc);
        [DllImport(Library)] public static extern uint stdgen_result_lod_count(ResultHandle result, uint layer, out uint count);
        [DllImport(Library)] public static extern uint stdgen_result_layer_lod(ResultHandle result, uint layer, uint lod, ref stdgen_lod_view view);
        [DllImport(Library)] public static extern uint stdgen_result_save_glb(ResultHandle result, IntPtr utf8Path);
        [DllImport(Library)] public static extern void stdgen_result_destroy(IntPtr result);

        /// <summary>A NUL-terminated C string as a .NET string (UTF-8).</summary>
        public static string Utf8String(IntPtr p)
        {
            if (p == IntPtr.Zero) return "";
            int n = 0;
            while (Marshal.ReadByte(p, n) != 0) n++;
            byte[] bytes = new byte[n];
            Marshal.Copy(p, bytes, 0, n);
            return Encoding.UTF8.GetString(bytes);
        }

        /// <summary>A NUL-terminated UTF-8 copy of `s` in unmanaged memory; free with Marshal.FreeHGlobal.</summary>
        public static IntPtr Utf8Alloc(string s)
        {
            byte[] bytes = Encoding.UTF8.GetBytes(s);
            IntPtr p = Marshal.AllocHGlobal(bytes.Length + 1);
            Marshal.Copy(bytes, 0, p, bytes.Length);
            Marshal.WriteByte(p, bytes.Length, 0);
            return p;
        }

        /// <summary>Throws StdgenException (with the thread's last message) unless `status` is OK.</summary>
        public static void Check(uint status)
        {
            if (status != STDGEN_STATUS_OK) throw StdgenException.FromLast(status);
        }
    }

    /// <summary>A failed stdgen call: the status code, its name ("STDGEN_STATUS_...") and the library's
    /// message, which names the offending value.</summary>
    public sealed class StdgenException : Exception
    {
        public readonly uint Status;
        public readonly string StatusName;
        public readonly string NativeMessage;

        public StdgenException(uint status, string message)
            : base(Native.Utf8String(Native.stdgen_status_string(status)) + ": " + message)
        {
            Status = status;
            StatusName = Native.Utf8String(Native.stdgen_status_string(status));
            NativeMessage = message;
        }

        internal static StdgenException FromLast(uint status)
        {
            return new StdgenException(status, Native.Utf8String(Native.stdgen_last_error_message()));
        }

        internal static StdgenException Invalid(string message)
        {
            return new StdgenException(Native.STDGEN_STATUS_INVALID_ARGUMENT, message);
        }
    }

    /// <summary>Base of the five handles: null is invalid, release calls the matching _destroy.</summary>
    public abstract class StdgenHandle : SafeHandle
    {
        protected StdgenHandle() : base(IntPtr.Zero, true) { }
        public override bool IsInvalid { get { return handle == IntPtr.Zero; } }
    }

    public sealed class ContextHandle : StdgenHandle
    {
        protected override bool ReleaseHandle() { Native.stdgen_context_destroy(handle); return true; }
    }

    public sealed class ModelHandle : StdgenHandle
    {
        protected override bool ReleaseHandle() { Native.stdgen_model_destroy(handle); return true; }
    }

    public sealed class DiffusionHandle : StdgenHandle
    {
        protected override bool ReleaseHandle() { Native.stdgen_diffusion_destroy(handle); return true; }
    }

    public sealed class ResultHandle : StdgenHandle
    {
        protected override bool ReleaseHandle() { Native.stdgen_result_destroy(handle); return true; }
    }

    /// <summary>Releasing a running job cancels it. Without a progress callback it returns at once
    /// (stdgen_job_release: the job's thread ends by itself, so a finalizer or Dispose on the game thread
    /// never waits); with one it waits for the job's next progress point (stdgen_job_destroy), because
    /// the callback must stay alive as long as the job's thread may call it.</summary>
    public sealed class JobHandle : StdgenHandle
    {
        // The job's progress callback, kept alive (even through finalization) until the job is destroyed.
        internal GCHandle progress;

        protected override bool ReleaseHandle()
        {
            if (progress.IsAllocated)
            {
                Native.stdgen_job_destroy(handle);
                progress.Free();
            }
            else
            {
                Native.stdgen_job_release(handle);
            }
            return true;
        }
    }

    /// <summary>Marks a static method that native code calls, for ahead-of-time compilers: Unity's IL2CPP
    /// matches the attribute by its name in any namespace (Unity's own is AOT.MonoPInvokeCallbackAttribute;
    /// this one keeps the bindings free of UnityEngine) and then emits a native entry point for it.</summary>
    [AttributeUsage(AttributeTargets.Method)]
    public sealed class MonoPInvokeCallbackAttribute : Attribute
    {
        public readonly Type DelegateType;
        public MonoPInvokeCallbackAttribute(Type delegateType) { DelegateType = delegateType; }
    }

    /// <summary>Progress callback: the stage (STDGEN_STAGE_*) and the fraction of it done; return true to
    /// cancel. Called between GPU submissions, on the job's thread for jobs. Native code calls one static
    /// trampoline (marked for IL2CPP) with a GCHandle of the callback as its user data, so it works under
    /// Mono, .NET and Unity's IL2CPP alike.</summary>
    public delegate bool ProgressCallback(uint stage, float fraction);

    /// <summary>Wraps a ProgressCallback for the C ABI: the static trampoline as the function pointer, a
    /// GCHandle of this object as its user data. An exception in the callback cancels and is kept to be
    /// thrown by the call (or TakeResult).</summary>
    internal sealed class ProgressThunk
    {
        readonly ProgressCallback callback;
        internal Exception Error;
        /// <summary>Held until the call returns (synchronous) or the job is destroyed.</summary>
        internal GCHandle Self;

        // One delegate for every callback, kept alive for the process; its pointer is what stdgen calls.
        static readonly Native.ProgressFn trampoline = Trampoline;
        internal static readonly IntPtr TrampolinePointer = Marshal.GetFunctionPointerForDelegate(trampoline);

        internal ProgressThunk(ProgressCallback callback)
        {
            this.callback = callback;
            Self = GCHandle.Alloc(this);
        }

        [MonoPInvokeCallback(typeof(Native.ProgressFn))]
        static int Trampoline(IntPtr user, uint stage, float fraction)
        {
            ProgressThunk t = user == IntPtr.Zero ? null : GCHandle.FromIntPtr(user).Target as ProgressThunk;
            return t == null ? 0 : t.Call(stage, fraction);
        }

        int Call(uint stage, float fraction)
        {
            try { return callback(stage, fraction) ? 1 : 0; }
            catch (Exception e) { Error = e; return 1; }
        }

        internal void Free()
        {
            if (Self.IsAllocated) Self.Free();
        }

        internal void ThrowIfFailed()
        {
            if (Error != null) throw new StdgenException(Native.STDGEN_STATUS_CANCELLED, "the progress callback threw: " + Error);
        }
    }

    /// <summary>The progress stages (STDGEN_STAGE_*), numbered in the order they run: cast a
    /// ProgressCallback's or JobProgress's `stage` to it for its name. Canonicalize and Multiview come first,
    /// in generations from a picture (the fraction counts denoising steps).</summary>
    public enum Stage : uint { Network = 1, Proposal = 2, Field = 3, Extract = 4, Canonicalize = 5, Multiview = 6 }

    /// <summary>stdgen_image.format: bytes per pixel R, G, B, A (straight alpha) or R, G, B.</summary>
    public enum PixelFormat : uint { Rgba8 = 1, Rgb8 = 2 }

    /// <summary>An image in managed memory: rows top-left first, tightly packed (Width * bytes per pixel per
    /// row). The input of GenerateFromPicture (e.g. Texture2D.GetRawTextureData of an RGBA32 texture, whose
    /// rows run bottom-up: flip them first), and what Result.PictureImage copies out (RGBA8).</summary>
    public sealed class ImageData
    {
        public readonly int Width;
        public readonly int Height;
        public readonly PixelFormat Format;
        public readonly byte[] Pixels;

        public ImageData(int width, int height, PixelFormat format, byte[] pixels)
        {
            if (format != PixelFormat.Rgba8 && format != PixelFormat.Rgb8) throw StdgenException.Invalid("image format " + (uint)format + " is not Rgba8 (1) or Rgb8 (2)");
            if (width < 0 || height < 0) throw StdgenException.Invalid("image size " + width + "x" + height + " is negative");
            if (pixels == null) throw StdgenException.Invalid("image pixels are null");
            long need = (long)width * height * BytesPerPixel(format);
            if (pixels.LongLength < need) throw StdgenException.Invalid("image pixels hold " + pixels.LongLength + " bytes, " + width + "x" + height + " " + format + " needs " + need);
            Width = width; Height = height; Format = format; Pixels = pixels;
        }

        public static int BytesPerPixel(PixelFormat format) { return format == PixelFormat.Rgb8 ? 3 : 4; }

        public int RowStride { get { return Width * BytesPerPixel(Format); } }
    }

    /// <summary>stdgen_diffusion_desc.kind: the multi-view pipeline (A-pose image -> six views) or the
    /// canonicalization pipeline (any pose -> A-pose image).</summary>
    public enum DiffusionKind : uint { Multiview = 1, Canonicalize = 2 }

    /// <summary>How a diffusion pipeline's conv and Linear weights are stored on the device
    /// (stdgen_diffusion_desc.flags): as the folder stores them, float16 or float32.</summary>
    public enum WeightPrecision : uint
    {
        Stored = 0,
        Float16 = Native.STDGEN_DIFFUSION_HALF,
        Float32 = Native.STDGEN_DIFFUSION_FLOAT32,
    }

    /// <summary>stdgen_result_picture_image's `which`: the A-pose image (index 0), the normal or colour views
    /// (index 0..5, camera order).</summary>
    public enum PictureImageKind : uint { APose = 0, Normal = 1, Color = 2 }

    /// <summary>The sampler settings of a generation from a picture (stdgen_picture_desc); zeros mean the
    /// released ones.</summary>
    public struct PictureOptions
    {
        /// <summary>Denoising steps of both pipelines (0: the released 40; at most 1000).</summary>
        public uint Steps;
        /// <summary>Seed of the noise (the same seed gives the same character on the same device).</summary>
        public ulong Seed;
        /// <summary>Canonicalization guidance (0: the released 5).</summary>
        public float CanonicalizeGuidance;
        /// <summary>Multi-view guidance (0: the released 3).</summary>
        public float MultiviewGuidance;
        /// <summary>Canonicalization image size (0 x 0: the released 1024 x 640; multiples of 64).</summary>
        public uint CanonicalizeHeight, CanonicalizeWidth;
        /// <summary>Multi-view image size (0 x 0: the released 1024 x 576; multiples of 64).</summary>
        public uint MultiviewHeight, MultiviewWidth;

        internal Native.stdgen_picture_desc ToNative()
        {
            Native.stdgen_picture_desc d = new Native.stdgen_picture_desc();
            d.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_picture_desc));
            d.steps = Steps;
            d.seed = Seed;
            d.canonicalize_guidance = CanonicalizeGuidance;
            d.multiview_guidance = MultiviewGuidance;
            d.canonicalize_height = CanonicalizeHeight; d.canonicalize_width = CanonicalizeWidth;
            d.multiview_height = MultiviewHeight; d.multiview_width = MultiviewWidth;
            return d;
        }
    }

    /// <summary>The intermediate images of a generation from a picture, copied out (RGBA8, opaque): the A-pose
    /// image and the six normal and six colour views in camera order (azimuth 0 = front, 45, 90, 180, 270, 315).</summary>
    public sealed class PictureImages
    {
        public ImageData APose;
        public ImageData[] Normals;
        public ImageData[] Colors;
    }

    /// <summary>What to generate; zeros mean the library's defaults (grid 256 x 256 x 384, body + cloth + hair).</summary>
    public struct GenerateOptions
    {
        public uint GridX, GridY, GridZ;
        public uint Layers;
        public bool Dense;
        public ulong MemoryBudget;
        /// <summary>Texture size per layer (0: no UV atlas, no textures; else 16..4096 texels).</summary>
        public uint TextureSize;
        /// <summary>Triangles per layer level (0 whole .. 4 hair); null or 0 = the library's default.</summary>
        public uint[] Triangles;
        /// <summary>Extra levels of detail per layer (0..STDGEN_MAX_LODS; 1/2, 1/4, ... of LOD0's triangles).</summary>
        public uint Lods;
        /// <summary>Optional; see ProgressCallback.</summary>
        public ProgressCallback Progress;

        public static GenerateOptions Grid(uint x, uint y, uint z)
        {
            GenerateOptions o = new GenerateOptions();
            o.GridX = x; o.GridY = y; o.GridZ = z;
            return o;
        }

        internal Native.stdgen_generate_desc ToNative(out ProgressThunk thunk)
        {
            Native.stdgen_generate_desc d = new Native.stdgen_generate_desc();
            d.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_generate_desc));
            d.grid_x = GridX; d.grid_y = GridY; d.grid_z = GridZ;
            d.layers = Layers;
            d.flags = Dense ? Native.STDGEN_GENERATE_DENSE : 0;
            d.memory_budget = MemoryBudget;
            d.triangles = new uint[5];
            if (Triangles != null)
            {
                if (Triangles.Length != 5) throw new ArgumentException("Triangles must have 5 entries (whole, nohair, body, cloth, hair), not " + Triangles.Length);
                Array.Copy(Triangles, d.triangles, 5);
            }
            d.texture_size = TextureSize;
            d.lod_count = Lods;
            d.lod_ratios = new float[Native.STDGEN_MAX_LODS];
            thunk = null;
            if (Progress != null)
            {
                thunk = new ProgressThunk(Progress);
                d.progress = ProgressThunk.TrampolinePointer;
                d.progress_user_data = GCHandle.ToIntPtr(thunk.Self);
            }
            return d;
        }
    }

    public sealed class Context : IDisposable
    {
        public readonly ContextHandle Handle;

        /// <param name="deviceIndex">-1: the default device (or STDGEN_DEVICE).</param>
        public Context(int deviceIndex = -1, bool validation = false)
        {
            if (deviceIndex < -1) throw StdgenException.Invalid("deviceIndex = " + deviceIndex + " (expected -1 or a device index)");
            Native.stdgen_context_desc d = new Native.stdgen_context_desc();
            d.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_context_desc));
            d.abi_version = Native.STDGEN_ABI_VERSION;
            d.device_index = deviceIndex;
            d.flags = validation ? Native.STDGEN_CONTEXT_VALIDATION : 0;
            ContextHandle h;
            Native.Check(Native.stdgen_context_create(ref d, out h));
            Handle = h;
        }

        /// <summary>Generates the built-in reference character, blocking this thread.</summary>
        public Result GenerateReference(GenerateOptions options)
        {
            ProgressThunk thunk;
            Native.stdgen_generate_desc d = options.ToNative(out thunk);
            ResultHandle r;
            uint status = Native.stdgen_generate_reference(Handle, ref d, out r);
            if (thunk != null)
            {
                thunk.Free();
                thunk.ThrowIfFailed();
            }
            Native.Check(status);
            return new Result(r, this);
        }

        /// <summary>Starts the reference character on a thread of stdgen's; returns at once.</summary>
        public Job SubmitReference(GenerateOptions options)
        {
            ProgressThunk thunk;
            Native.stdgen_generate_desc d = options.ToNative(out thunk);
            JobHandle j;
            uint status = Native.stdgen_job_submit_reference(Handle, ref d, out j);
            if (status != Native.STDGEN_STATUS_OK)
            {
                if (thunk != null) thunk.Free();
                Native.Check(status);
            }
            // The job's handle frees the callback's GCHandle once the job's thread is gone.
            if (thunk != null) j.progress = thunk.Self;
            return new Job(j, this, thunk);
        }

        public Model LoadModel(string path, string facePath = null)
        {
            return new Model(this, path, facePath);
        }

        /// <summary>Loads a diffusion pipeline folder: see DiffusionModel.</summary>
        public DiffusionModel LoadDiffusion(string path, DiffusionKind kind,
            WeightPrecision precision = WeightPrecision.Stored)
        {
            return new DiffusionModel(this, path, kind, precision);
        }

        /// <summary>Generates a layered character from one picture, blocking this thread: canonicalization to
        /// an A-pose image with `canonicalize` (null when the picture already is an A-pose front image), six
        /// normal and six colour views with `multiview`, then `model` (the S-LRM). The picture is RGBA8 (alpha
        /// is the matte) or RGB8, any size. The progress callback of `options` reports Stage.Canonicalize and
        /// Stage.Multiview after every denoising step (returning true cancels between steps: a
        /// StdgenException with STDGEN_STATUS_CANCELLED), then the network and extraction stages. The result
        /// keeps the intermediate images (Result.PictureImages).</summary>
        public Result GenerateFromPicture(Model model, DiffusionModel multiview, ImageData picture, DiffusionModel canonicalize, PictureOptions pictureOptions, GenerateOptions options)
        {
            ProgressThunk thunk;
            Native.stdgen_generate_desc d = options.ToNative(out thunk);
            ResultHandle r = null;
            uint status;
            try
            {
                status = CallWithPicture(model, multiview, picture, canonicalize, pictureOptions, ref d,
                    delegate(IntPtr canon, ref Native.stdgen_image image, ref Native.stdgen_picture_desc pd, ref Native.stdgen_generate_desc gd)
                    {
                        return Native.stdgen_generate_from_picture(Handle, model.Handle, canon, multiview.Handle, ref image, ref pd, ref gd, out r);
                    });
            }
            finally
            {
                if (thunk != null) thunk.Free();
            }
            if (thunk != null) thunk.ThrowIfFailed();
            Native.Check(status);
            return new Result(r, this);
        }

        /// <summary>Starts GenerateFromPicture on a thread of stdgen's and returns at once: every argument is
        /// checked now and the picture is copied. Job.Poll reports the denoising steps as Stage.Canonicalize
        /// and Stage.Multiview, Job.Cancel stops between steps, and the result of Job.TakeResult keeps the
        /// intermediate images.</summary>
        public Job SubmitPicture(Model model, DiffusionModel multiview, ImageData picture, DiffusionModel canonicalize, PictureOptions pictureOptions, GenerateOptions options)
        {
            ProgressThunk thunk;
            Native.stdgen_generate_desc d = options.ToNative(out thunk);
            JobHandle j = null;
            uint status = STDGEN_FAILED;
            try
            {
                status = CallWithPicture(model, multiview, picture, canonicalize, pictureOptions, ref d,
                    delegate(IntPtr canon, ref Native.stdgen_image image, ref Native.stdgen_picture_desc pd, ref Native.stdgen_generate_desc gd)
                    {
                        return Native.stdgen_job_submit_picture(Handle, model.Handle, canon, multiview.Handle, ref image, ref pd, ref gd, out j);
                    });
            }
            finally
            {
                if (status != Native.STDGEN_STATUS_OK && thunk != null) thunk.Free();
            }
            Native.Check(status);
            // The job's handle frees the callback's GCHandle once the job's thread is gone.
            if (thunk != null) j.progress = thunk.Self;
            return new Job(j, this, thunk);
        }

        const uint STDGEN_FAILED = 0xFFFFFFFF;

        delegate uint PictureCall(IntPtr canonicalize, ref Native.stdgen_image image, ref Native.stdgen_picture_desc pictureDesc, ref Native.stdgen_generate_desc desc);

        /// <summary>Checks the picture arguments and runs `call` with the picture pinned, its native
        /// descriptors, and canonicalize's handle (or NULL) held for the call.</summary>
        static uint CallWithPicture(Model model, DiffusionModel multiview, ImageData picture, DiffusionModel canonicalize, PictureOptions pictureOptions, ref Native.stdgen_generate_desc d, PictureCall call)
        {
            if (model == null) throw StdgenException.Invalid("model is null");
            if (multiview == null) throw StdgenException.Invalid("multiview pipeline is null");
            if (picture == null) throw StdgenException.Invalid("picture is null");
            Native.stdgen_picture_desc pd = pictureOptions.ToNative();
            Native.stdgen_image image = new Native.stdgen_image();
            image.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_image));
            image.format = (uint)picture.Format;
            image.width = (uint)picture.Width;
            image.height = (uint)picture.Height;
            image.row_stride = (uint)picture.RowStride;
            GCHandle pin = GCHandle.Alloc(picture.Pixels, GCHandleType.Pinned);
            bool canonRef = false;
            try
            {
                image.pixels = pin.AddrOfPinnedObject();
                IntPtr canon = IntPtr.Zero;
                if (canonicalize != null)
                {
                    // Kept alive (not released by another thread's Dispose) for the call, as the marshaller
                    // does for the SafeHandle arguments.
                    canonicalize.Handle.DangerousAddRef(ref canonRef);
                    canon = canonicalize.Handle.DangerousGetHandle();
                }
                return call(canon, ref image, ref pd, ref d);
            }
            finally
            {
                if (canonRef) canonicalize.Handle.DangerousRelease();
                pin.Free();
            }
        }

        public void Dispose() { Handle.Dispose(); }
    }

    public sealed class Model : IDisposable
    {
        public readonly ModelHandle Handle;
        public readonly Context Context;

        public Model(Context context, string path, string facePath = null)
        {
            if (path == null) throw StdgenException.Invalid("model path is null");
            Context = context;
            Native.stdgen_model_desc d = new Native.stdgen_model_desc();
            d.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_model_desc));
            d.path = Native.Utf8Alloc(path);
            d.face_path = facePath == null ? IntPtr.Zero : Native.Utf8Alloc(facePath);
            try
            {
                ModelHandle m;
                Native.Check(Native.stdgen_model_load(context.Handle, ref d, out m));
                Handle = m;
            }
            finally
            {
                Marshal.FreeHGlobal(d.path);
                if (d.face_path != IntPtr.Zero) Marshal.FreeHGlobal(d.face_path);
            }
        }

        public void Dispose() { Handle.Dispose(); }
    }

    /// <summary>A diffusion pipeline loaded on a context's device (stdgen_diffusion_load): the folder that
    /// `stdgen convert --stage multiview|canonicalize` writes, every component's keys and shapes checked.
    /// `precision` picks how the conv and Linear weights are stored on the device: as the folder stores them
    /// (the default; float16 for full-size conversions), float16 (STDGEN_DIFFUSION_HALF: half the device
    /// memory) or float32 (STDGEN_DIFFUSION_FLOAT32); the sums are float32 either way. May be shared between
    /// threads.</summary>
    public sealed class DiffusionModel : IDisposable
    {
        public readonly DiffusionHandle Handle;
        public readonly Context Context;
        public readonly DiffusionKind Kind;
        public readonly WeightPrecision Precision;

        public DiffusionModel(Context context, string path, DiffusionKind kind,
            WeightPrecision precision = WeightPrecision.Stored)
        {
            if (context == null) throw StdgenException.Invalid("context is null");
            if (path == null) throw StdgenException.Invalid("diffusion pipeline path is null");
            Context = context;
            Kind = kind;
            if (precision != WeightPrecision.Stored && precision != WeightPrecision.Float16
                && precision != WeightPrecision.Float32)
                throw StdgenException.Invalid("precision = " + (uint)precision + " is not a WeightPrecision");
            Precision = precision;
            Native.stdgen_diffusion_desc d = new Native.stdgen_diffusion_desc();
            d.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_diffusion_desc));
            d.kind = (uint)kind;
            d.flags = (uint)precision;
            d.path = Native.Utf8Alloc(path);
            try
            {
                DiffusionHandle h;
                Native.Check(Native.stdgen_diffusion_load(context.Handle, ref d, out h));
                Handle = h;
            }
            finally
            {
                Marshal.FreeHGlobal(d.path);
            }
        }

        public void Dispose() { Handle.Dispose(); }
    }

    public enum JobState : uint { Queued = 1, Running = 2, Done = 3, Failed = 4, Cancelled = 5 }

    public struct JobProgress
    {
        public JobState State;
        /// <summary>STDGEN_STAGE_* (cast to Stage for its name: 1 network, 2 proposal, 3 field, 4 extraction; 0 before the first report).</summary>
        public uint Stage;
        public float Fraction;
        /// <summary>The final status when failed or cancelled, else 0.</summary>
        public uint Status;
        public bool Finished { get { return State == JobState.Done || State == JobState.Failed || State == JobState.Cancelled; } }
    }

    /// <summary>A generation on a thread of stdgen's. Poll it once per frame; Dispose cancels it if it still runs.</summary>
    public sealed class Job : IDisposable
    {
        public readonly JobHandle Handle;
        public readonly Context Context;

        readonly ProgressThunk progress;

        internal Job(JobHandle handle, Context context, ProgressThunk progress)
        {
            Handle = handle;
            Context = context;
            this.progress = progress;
        }

        /// <summary>The state now; never blocks on the work.</summary>
        public JobProgress Poll()
        {
            Native.stdgen_job_progress p = new Native.stdgen_job_progress();
            p.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_job_progress));
            Native.Check(Native.stdgen_job_poll(Handle, ref p));
            JobProgress r = new JobProgress();
            r.State = (JobState)p.state; r.Stage = p.stage; r.Fraction = p.fraction; r.Status = p.status;
            return r;
        }

        /// <summary>True once finished, false when `timeoutMs` passed first.</summary>
        public bool Wait(uint timeoutMs = Native.STDGEN_WAIT_FOREVER)
        {
            uint s = Native.stdgen_job_wait(Handle, timeoutMs);
            if (s == Native.STDGEN_STATUS_TIMEOUT) return false;
            Native.Check(s);
            return true;
        }

        public void Cancel() { Native.Check(Native.stdgen_job_cancel(Handle)); }

        /// <summary>The result of a done job (once); throws with the job's status if it failed or was cancelled.</summary>
        public Result TakeResult()
        {
            ResultHandle r;
            uint status = Native.stdgen_job_take_result(Handle, out r);
            if (status != Native.STDGEN_STATUS_OK && progress != null) progress.ThrowIfFailed();
            Native.Check(status);
            return new Result(r, Context);
        }

        public void Dispose() { Handle.Dispose(); }
    }

    /// <summary>stdgen_copy_desc's choices (STDGEN_FRAME_*, STDGEN_WINDING_*, ...).</summary>
    public enum Frame : uint { Gltf = 0, Godot = 0, Unreal = 1 }
    public enum Winding : uint { Ccw = 0, Cw = 1 }
    public enum IndexFormat : uint { U32 = 0, U16 = 1, Auto = 2 }

    /// <summary>One layer copied out of a result into managed arrays, in the frame and winding asked for.</summary>
    public sealed class MeshData
    {
        public string Name;
        public uint Semantic;
        public int VertexCount;
        /// <summary>3 floats per vertex.</summary>
        public float[] Positions;
        /// <summary>3 floats per vertex.</summary>
        public float[] Normals;
        /// <summary>RGBA floats in [0, 1], 4 per vertex.</summary>
        public float[] Colors;
        /// <summary>2 floats per vertex, or null when the layer has none.</summary>
        public float[] Uvs;
        /// <summary>3 per triangle; exactly one of Indices32 / Indices16 is set (Auto picks 16 bits where they fit).</summary>
        public uint[] Indices32;
        public ushort[] Indices16;
        public int IndexCount { get { return Indices32 != null ? Indices32.Length : Indices16.Length; } }
    }

    /// <summary>A layer's metadata from stdgen_result_layer (borrowed pointers stay inside Result).</summary>
    public struct LayerInfo
    {
        public string Name;
        public uint Semantic;
        public uint VertexCount;
        public uint IndexCount;
        public bool Empty;
        public bool HasUvs;
        public float[] BoundsMin;
        public float[] BoundsMax;
    }

    /// <summary>A generated layered character. Immutable; may be read from several threads.</summary>
    public sealed class Result : IDisposable
    {
        public readonly ResultHandle Handle;
        /// <summary>Kept so the context lives as long as its results.</summary>
        public readonly Context Context;

        internal Result(ResultHandle handle, Context context) { Handle = handle; Context = context; }

        public int LayerCount
        {
            get
            {
                uint n;
                Native.Check(Native.stdgen_result_layer_count(Handle, out n));
                return (int)n;
            }
        }

        /// <summary>Number of textures (per textured layer: base colour, then normal map).</summary>
        public int TextureCount
        {
            get
            {
                uint n;
                Native.Check(Native.stdgen_result_texture_count(Handle, out n));
                return (int)n;
            }
        }

        /// <summary>The raw texture view (its pixels are valid while this Result is not disposed).</summary>
        public Native.stdgen_texture_view Texture(int index)
        {
            if (index < 0) throw StdgenException.Invalid("texture index " + index + " is negative");
            Native.stdgen_texture_view v = new Native.stdgen_texture_view();
            v.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_texture_view));
            Native.Check(Native.stdgen_result_texture(Handle, (uint)index, ref v));
            return v;
        }

        /// <summary>The raw view (its pointers are valid while this Result is not disposed).</summary>
        public Native.stdgen_layer_view View(int index)
        {
            if (index < 0) throw StdgenException.Invalid("layer index " + index + " is negative");
            Native.stdgen_layer_view v = new Native.stdgen_layer_view();
            v.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_layer_view));
            v.bounds_min = new float[3];
            v.bounds_max = new float[3];
            Native.Check(Native.stdgen_result_layer(Handle, (uint)index, ref v));
            return v;
        }

        public LayerInfo Layer(int index)
        {
            Native.stdgen_layer_view v = View(index);
            LayerInfo l = new LayerInfo();
            l.Name = Native.Utf8String(v.name);
            l.Semantic = v.semantic;
            l.VertexCount = v.vertex_count;
            l.IndexCount = v.index_count;
            l.Empty = v.empty != 0;
            l.HasUvs = v.has_uvs != 0;
            l.BoundsMin = v.bounds_min;
            l.BoundsMax = v.bounds_max;
            return l;
        }

        /// <summary>Number of levels of detail of layer `index` (1: the layer itself, plus the extra levels
        /// asked for with stdgen_generate_desc.lod_count).</summary>
        public int LodCount(int index)
        {
            if (index < 0) throw StdgenException.Invalid("layer index " + index + " is negative");
            uint n;
            Native.Check(Native.stdgen_result_lod_count(Handle, (uint)index, out n));
            return (int)n;
        }

        /// <summary>Level `lod` of layer `index` (its index pointer is valid while this Result is not disposed).</summary>
        public Native.stdgen_lod_view Lod(int index, int lod)
        {
            if (index < 0) throw StdgenException.Invalid("layer index " + index + " is negative");
            if (lod < 0) throw StdgenException.Invalid("lod " + lod + " is negative");
            Native.stdgen_lod_view v = new Native.stdgen_lod_view();
            v.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_lod_view));
            Native.Check(Native.stdgen_result_layer_lod(Handle, (uint)index, (uint)lod, ref v));
            return v;
        }

        /// <summary>Copies layer `index` through stdgen_result_layer_copy (f32 colours and UVs); `lod` picks
        /// the level of detail whose indices are copied (the vertices are the same for every level).</summary>
        public MeshData CopyLayer(int index, Frame frame = Frame.Gltf, Winding winding = Winding.Ccw, IndexFormat indexFormat = IndexFormat.U32, int lod = 0)
        {
            if (lod < 0) throw StdgenException.Invalid("lod " + lod + " is negative");
            LayerInfo info = Layer(index);
            Native.stdgen_copy_desc d = new Native.stdgen_copy_desc();
            d.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_copy_desc));
            d.lod = (uint)lod;
            d.frame = (uint)frame;
            d.winding = (uint)winding;
            d.index_format = (uint)indexFormat;
            Native.stdgen_copy_sizes s = new Native.stdgen_copy_sizes();
            s.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_copy_sizes));
            Native.Check(Native.stdgen_result_layer_copy_bounds(Handle, (uint)index, ref d, ref s));

            MeshData m = new MeshData();
            m.Name = info.Name;
            m.Semantic = info.Semantic;
            m.VertexCount = (int)s.vertex_count;
            m.Positions = new float[3 * s.vertex_count];
            m.Normals = new float[3 * s.vertex_count];
            m.Colors = new float[4 * s.vertex_count];
            m.Uvs = s.has_uvs != 0 ? new float[2 * s.vertex_count] : null;
            Array indices;
            if (s.index_size == 2) { m.Indices16 = new ushort[s.index_count]; indices = m.Indices16; }
            else { m.Indices32 = new uint[s.index_count]; indices = m.Indices32; }

            GCHandle[] pins = new GCHandle[5];
            try
            {
                d.positions = Pin(m.Positions, 4, ref pins[0]);
                d.normals = Pin(m.Normals, 4, ref pins[1]);
                d.colors = Pin(m.Colors, 4, ref pins[2]);
                if (m.Uvs != null) d.uvs = Pin(m.Uvs, 4, ref pins[3]);
                d.indices = Pin(indices, (int)s.index_size, ref pins[4]);
                Native.Check(Native.stdgen_result_layer_copy(Handle, (uint)index, ref d));
            }
            finally
            {
                for (int i = 0; i < pins.Length; i++) if (pins[i].IsAllocated) pins[i].Free();
            }
            return m;
        }

        static Native.stdgen_buffer Pin(Array a, int elementSize, ref GCHandle pin)
        {
            Native.stdgen_buffer b = new Native.stdgen_buffer();
            if (a.Length == 0) return b;  // an empty layer: nothing to copy
            pin = GCHandle.Alloc(a, GCHandleType.Pinned);
            b.data = pin.AddrOfPinnedObject();
            b.size = (ulong)a.Length * (ulong)elementSize;
            return b;
        }

        /// <summary>One intermediate image of a generation from a picture (stdgen_result_picture_image),
        /// copied out as RGBA8: `which` APose (index 0), Normal or Color (index 0..5, camera order). A result
        /// not made by GenerateFromPicture has none (STDGEN_STATUS_INVALID_ARGUMENT).</summary>
        public ImageData PictureImage(PictureImageKind which, int index = 0)
        {
            if (index < 0) throw StdgenException.Invalid("picture image index " + index + " is negative");
            Native.stdgen_image v = new Native.stdgen_image();
            v.struct_size = (uint)Marshal.SizeOf(typeof(Native.stdgen_image));
            Native.Check(Native.stdgen_result_picture_image(Handle, (uint)which, (uint)index, ref v));
            if (v.format != Native.STDGEN_PIXEL_RGBA8 || v.row_stride < 4 * v.width)
                throw new StdgenException(Native.STDGEN_STATUS_INTERNAL, "picture image format " + v.format + ", row stride " + v.row_stride + " for width " + v.width);
            int w = (int)v.width, h = (int)v.height, row = 4 * w;
            byte[] px = new byte[row * h];
            for (int y = 0; y < h; y++) Marshal.Copy(new IntPtr(v.pixels.ToInt64() + (long)y * v.row_stride), px, y * row, row);
            return new ImageData(w, h, PixelFormat.Rgba8, px);
        }

        /// <summary>All intermediate images of a generation from a picture, copied out: the A-pose image
        /// and the six normal and six colour views.</summary>
        public PictureImages PictureImages()
        {
            PictureImages p = new PictureImages();
            p.APose = PictureImage(PictureImageKind.APose, 0);
            p.Normals = new ImageData[PictureViews];
            p.Colors = new ImageData[PictureViews];
            for (int i = 0; i < PictureViews; i++)
            {
                p.Normals[i] = PictureImage(PictureImageKind.Normal, i);
                p.Colors[i] = PictureImage(PictureImageKind.Color, i);
            }
            return p;
        }

        /// <summary>The generated views of the multi-view pipeline (the StdGEN cameras).</summary>
        public const int PictureViews = 6;

        /// <summary>Writes the result as GLB (one named mesh per non-empty layer); atomic.</summary>
        public void SaveGlb(string path)
        {
            if (path == null) throw StdgenException.Invalid("GLB path is null");
            IntPtr p = Native.Utf8Alloc(path);
            try { Native.Check(Native.stdgen_result_save_glb(Handle, p)); }
            finally { Marshal.FreeHGlobal(p); }
        }

        public void Dispose() { Handle.Dispose(); }
    }
}
