// Console test of the C# bindings against the real libstdgen.so (mono, lavapipe, STDGEN_VALIDATION=1).
//   Test.exe <layout.txt from tests/layout.c> <scratch dir> <folder of libstdgen.so and the stdgen CLI> <repository root>
// Prints one PASS line and exits 0, or prints FAIL lines and exits 1.
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.IO;
using System.Reflection;
using System.Runtime.InteropServices;
using System.Text;
using System.Text.RegularExpressions;
using System.Threading;
using Stdgen;

static class Test
{
    static int failures = 0;
    static int checks = 0;
    static readonly List<string> logged = new List<string>();  // errors and warnings
    static readonly List<string> info = new List<string>();
    // Kept in a static field: the library calls it for as long as it is installed.
    static Native.LogFn logFn = OnLog;

    static void OnLog(IntPtr user, uint level, IntPtr message)
    {
        string m = Native.Utf8String(message);
        lock (logged)
        {
            if (level <= 2) logged.Add(level + ": " + m);
            else info.Add(m);
        }
    }

    static void Check(bool ok, string what)
    {
        checks++;
        if (!ok) { failures++; Console.WriteLine("FAIL: " + what); }
    }

    static void Throws(Action a, string statusName, string fragment, string what)
    {
        try
        {
            a();
            Check(false, what + ": no exception");
        }
        catch (StdgenException e)
        {
            Check(e.StatusName == statusName, what + ": status " + e.StatusName + ", expected " + statusName);
            Check(e.NativeMessage.Contains(fragment), what + ": message '" + e.NativeMessage + "' lacks '" + fragment + "'");
            Check(e.Message.StartsWith(statusName + ": "), what + ": exception text '" + e.Message + "'");
        }
    }

    // Struct sizes, field offsets and the V2 minimum sizes against the C compiler's (both directions).
    static void CheckLayout(string layoutPath)
    {
        Dictionary<string, long> c = new Dictionary<string, long>();
        foreach (string line in File.ReadAllLines(layoutPath))
        {
            string[] parts = line.Split(' ');
            if (parts.Length == 2) c[parts[0]] = long.Parse(parts[1]);
        }
        Check(c.Count > 60, "layout file has " + c.Count + " entries");
        HashSet<string> seen = new HashSet<string>();
        int structs = 0;
        foreach (Type t in typeof(Native).GetNestedTypes(BindingFlags.Public))
        {
            if (!t.IsValueType || !t.Name.StartsWith("stdgen_")) continue;
            structs++;
            long size;
            Check(c.TryGetValue(t.Name, out size), t.Name + " is not in the C layout");
            Check(Marshal.SizeOf(t) == size, t.Name + ": C# size " + Marshal.SizeOf(t) + ", C size " + size);
            seen.Add(t.Name);
            foreach (FieldInfo f in t.GetFields(BindingFlags.Public | BindingFlags.Instance))
            {
                string key = t.Name + "." + f.Name;
                long off;
                Check(c.TryGetValue(key, out off), key + " is not in the C layout");
                long cs = Marshal.OffsetOf(t, f.Name).ToInt64();
                Check(cs == off, key + ": C# offset " + cs + ", C offset " + off);
                seen.Add(key);
                // The field's own size: catches a narrower type hidden by alignment padding, or a wrong array length.
                long fsize;
                Check(c.TryGetValue(key + ".size", out fsize), key + ".size is not in the C layout");
                MarshalAsAttribute m = (MarshalAsAttribute)Attribute.GetCustomAttribute(f, typeof(MarshalAsAttribute));
                long csize = m != null && m.Value == UnmanagedType.ByValArray
                    ? m.SizeConst * Marshal.SizeOf(f.FieldType.GetElementType())
                    : Marshal.SizeOf(f.FieldType);
                Check(csize == fsize, key + ": C# field size " + csize + ", C field size " + fsize);
                seen.Add(key + ".size");
            }
        }
        Check(structs == 19, "C# declares " + structs + " structs, expected 19");
        foreach (FieldInfo f in typeof(Native).GetFields(BindingFlags.Public | BindingFlags.Static))
        {
            if (!f.Name.EndsWith("_SIZE_V2") && f.Name != "STDGEN_ABI_VERSION") continue;
            long v;
            Check(c.TryGetValue(f.Name, out v), f.Name + " is not in the C layout");
            Check(Convert.ToInt64(f.GetValue(null)) == v, f.Name + ": C# " + f.GetValue(null) + ", C " + v);
            seen.Add(f.Name);
        }
        foreach (string k in c.Keys) Check(seen.Contains(k), k + " (C) has no C# counterpart");
    }

    /// <summary>Every integer constant of Native equals the header's #define of the same name (plain numbers,
    /// `(1 << n)`, UINT32_MAX and ORs of earlier defines), so a flag added to the C ABI cannot be bound
    /// with another value.</summary>
    static void CheckConstants(string header)
    {
        Dictionary<string, long> defs = new Dictionary<string, long>();
        Regex define = new Regex(@"^#define (STDGEN_\w+) (.+)$");
        foreach (string line in File.ReadAllLines(header))
        {
            Match m = define.Match(line.Trim());
            if (!m.Success) continue;
            string e = m.Groups[2].Value.Trim();
            long v = 0;
            bool ok = true;
            foreach (string part in e.Trim('(', ')').Split('|'))
            {
                string t = part.Trim().Trim('(', ')').Trim();
                Match shift = Regex.Match(t, @"^(\d+)u? << (\d+)$");
                long x;
                if (shift.Success) v |= long.Parse(shift.Groups[1].Value) << int.Parse(shift.Groups[2].Value);
                else if (t == "UINT32_MAX") v |= 0xFFFFFFFFL;
                else if (defs.TryGetValue(t, out x)) v |= x;
                else if (long.TryParse(t.TrimEnd('u', 'U'), out x)) v |= x;
                else ok = false;
            }
            if (ok) defs[m.Groups[1].Value] = v;
        }
        Check(defs.Count > 80, "the header gave " + defs.Count + " integer defines");
        int compared = 0;
        foreach (FieldInfo f in typeof(Native).GetFields(BindingFlags.Public | BindingFlags.Static))
        {
            if (!f.IsLiteral || !f.Name.StartsWith("STDGEN_")) continue;
            object cv = f.GetValue(null);
            if (cv is float || cv is double) continue;
            long hv;
            Check(defs.TryGetValue(f.Name, out hv), f.Name + " is not an integer #define of the header");
            Check(Convert.ToInt64(cv) == hv, f.Name + ": C# " + cv + ", header " + hv);
            compared++;
        }
        Check(compared > 60, "compared " + compared + " constants with the header");
        Check(defs.ContainsKey("STDGEN_DIFFUSION_FLOAT32") && defs["STDGEN_DIFFUSION_FLOAT32"] == Native.STDGEN_DIFFUSION_FLOAT32,
            "STDGEN_DIFFUSION_FLOAT32 parsed from the header");
    }

    static float[] Floats(IntPtr p, int n)
    {
        float[] a = new float[n];
        if (n > 0) Marshal.Copy(p, a, 0, n);
        return a;
    }

    static int[] Ints(IntPtr p, int n)
    {
        int[] a = new int[n];
        if (n > 0) Marshal.Copy(p, a, 0, n);
        return a;
    }

    static bool Equal(float[] a, float[] b)
    {
        if (a.Length != b.Length) return false;
        for (int i = 0; i < a.Length; i++) if (a[i] != b[i]) return false;
        return true;
    }

    static void Run(string scratch, string libDir, string repo)
    {
        Check(Native.stdgen_abi_version() == Native.STDGEN_ABI_VERSION, "ABI " + Native.stdgen_abi_version());
        Native.Check(Native.stdgen_set_log_callback(logFn, IntPtr.Zero, 3));
        // Odd, unequal axes: a swapped or rounded grid shows.
        GenerateOptions small = GenerateOptions.Grid(21, 19, 33);
        small.Lods = 2;
        using (Context ctx = new Context())
        {
            int polls = 0;
            JobProgress p;
            Result result;
            using (Job job = ctx.SubmitReference(small))
            {
                DateTime deadline = DateTime.UtcNow.AddSeconds(60);
                JobState last = JobState.Queued;
                while (true)
                {
                    p = job.Poll();
                    polls++;
                    Check(p.State >= last, "job state went back from " + last + " to " + p.State);
                    last = p.State;
                    if (p.Finished) break;
                    if (DateTime.UtcNow > deadline) { Check(false, "job did not finish in 60 s"); return; }
                    Thread.Sleep(2);  // a frame
                }
                Check(p.State == JobState.Done && p.Stage == 4 && p.Fraction == 1, "job ended " + p.State + " stage " + p.Stage + " " + p.Fraction);
                result = job.TakeResult();
                Throws(delegate { job.TakeResult(); }, "STDGEN_STATUS_NOT_READY", "", "second TakeResult");
            }
            using (result)
            {
                Check(result.LayerCount == 3, "layer count " + result.LayerCount);
                string[] names = { "body", "cloth", "hair" };
                for (int i = 0; i < result.LayerCount && i < 3; i++)
                {
                    LayerInfo info = result.Layer(i);
                    Native.stdgen_layer_view v = result.View(i);
                    Check(info.Name == names[i], "layer " + i + " is '" + info.Name + "'");
                    Check(info.VertexCount > 0 && info.IndexCount > 0 && info.IndexCount % 3 == 0, info.Name + " counts " + info.VertexCount + "/" + info.IndexCount);
                    MeshData m = result.CopyLayer(i);
                    Check(m.VertexCount == info.VertexCount, info.Name + " copied " + m.VertexCount + " vertices, view has " + info.VertexCount);
                    Check(m.Indices32 != null && m.IndexCount == info.IndexCount, info.Name + " copied " + m.IndexCount + " indices");
                    int n = (int)info.VertexCount;
                    Check(Equal(m.Positions, Floats(v.positions, 3 * n)), info.Name + ": copied positions differ from the view");
                    Check(Equal(m.Normals, Floats(v.normals, 3 * n)), info.Name + ": copied normals differ from the view");
                    Check(Equal(m.Colors, Floats(v.colors, 4 * n)), info.Name + ": copied colours differ from the view");
                    int[] vi = Ints(v.indices, (int)info.IndexCount);
                    bool same = true, inRange = true;
                    for (int k = 0; k < vi.Length; k++) { same &= vi[k] == (int)m.Indices32[k]; inRange &= (uint)vi[k] < info.VertexCount; }
                    Check(same, info.Name + ": copied indices differ from the view");
                    Check(inRange, info.Name + ": an index is out of range");
                    Check(m.Uvs == null && !info.HasUvs, info.Name + ": UVs without a texture");

                    // Unreal frame, clockwise, 16-bit where they fit: (x, y, z) -> (100 z, -100 x, 100 y), (a, b, c) -> (a, c, b).
                    MeshData u = result.CopyLayer(i, Frame.Unreal, Winding.Cw, IndexFormat.Auto);
                    Check(u.Indices16 != null && u.Indices32 == null, info.Name + ": Auto did not give 16-bit indices for " + n + " vertices");
                    bool frameOk = true;
                    for (int k = 0; k < n; k++)
                    {
                        frameOk &= Math.Abs(u.Positions[3 * k] - 100 * m.Positions[3 * k + 2]) < 1e-4f;
                        frameOk &= Math.Abs(u.Positions[3 * k + 1] + 100 * m.Positions[3 * k]) < 1e-4f;
                        frameOk &= Math.Abs(u.Positions[3 * k + 2] - 100 * m.Positions[3 * k + 1]) < 1e-4f;
                    }
                    Check(frameOk, info.Name + ": Unreal positions are not (100 z, -100 x, 100 y) within 1e-4");
                    bool windOk = u.Indices16 != null;
                    for (int t = 0; windOk && t < vi.Length / 3; t++)
                        windOk = u.Indices16[3 * t] == vi[3 * t] && u.Indices16[3 * t + 1] == vi[3 * t + 2] && u.Indices16[3 * t + 2] == vi[3 * t + 1];
                    Check(windOk, info.Name + ": clockwise indices are not (a, c, b)");

                    // Levels of detail: index buffers over the same vertices, fewer triangles level by level.
                    Check(result.LodCount(i) == 3, info.Name + ": " + result.LodCount(i) + " levels, expected 3");
                    Native.stdgen_lod_view l0 = result.Lod(i, 0);
                    Check(l0.index_count == info.IndexCount && l0.indices == v.indices, info.Name + ": level 0 is not the layer's own indices");
                    uint prevTris = l0.triangle_count;
                    for (int k = 1; k < 3; k++)
                    {
                        Native.stdgen_lod_view lv = result.Lod(i, k);
                        // Never more triangles; fewer for the body. At this tiny grid the hair's few hundred triangles
                        // can reach the 1 % error cap, and a level then repeats the previous one.
                        bool fewer = info.Name == "body" ? lv.triangle_count < prevTris : lv.triangle_count <= prevTris;
                        Check(lv.triangle_count > 0 && fewer, info.Name + " LOD" + k + ": " + lv.triangle_count + " triangles after " + prevTris);
                        prevTris = lv.triangle_count;
                        MeshData c = result.CopyLayer(i, Frame.Gltf, Winding.Ccw, IndexFormat.U32, k);
                        Check(c.VertexCount == n && c.IndexCount == (int)lv.index_count, info.Name + " LOD" + k + ": copied " + c.IndexCount + " indices, view has " + lv.index_count);
                        int[] li = Ints(lv.indices, (int)lv.index_count);
                        bool lodSame = true;
                        for (int q = 0; q < li.Length; q++) lodSame &= li[q] == (int)c.Indices32[q] && (uint)li[q] < info.VertexCount;
                        Check(lodSame, info.Name + " LOD" + k + ": copied indices differ from the view or are out of range");
                    }
                    int layerIndex = i;
                    Throws(delegate { result.Lod(layerIndex, 3); }, "STDGEN_STATUS_INVALID_ARGUMENT", "lod 3", "Lod(" + i + ", 3)");
                    Throws(delegate { result.CopyLayer(layerIndex, Frame.Gltf, Winding.Ccw, IndexFormat.U32, 5); }, "STDGEN_STATUS_INVALID_ARGUMENT", "lod 5", "CopyLayer(lod 5)");
                }

                Throws(delegate { result.Layer(7); }, "STDGEN_STATUS_INVALID_ARGUMENT", "7", "Layer(7)");
                Throws(delegate { result.Layer(-2); }, "STDGEN_STATUS_INVALID_ARGUMENT", "-2", "Layer(-2)");
                string missingDir = Path.Combine(scratch, "no-such-dir", "x.glb");
                Throws(delegate { result.SaveGlb(missingDir); }, "STDGEN_STATUS_IO", missingDir, "SaveGlb into a missing folder");

                string glb = Path.Combine(scratch, "csharp.glb");
                result.SaveGlb(glb);
                byte[] bytes = File.ReadAllBytes(glb);
                Check(bytes.Length > 20 && bytes[0] == 'g' && bytes[1] == 'l' && bytes[2] == 'T' && bytes[3] == 'F', "GLB magic");
                Check(BitConverter.ToUInt32(bytes, 4) == 2, "GLB version " + BitConverter.ToUInt32(bytes, 4));
                Check(BitConverter.ToUInt32(bytes, 8) == bytes.Length, "GLB length field " + BitConverter.ToUInt32(bytes, 8) + " vs file " + bytes.Length);
            }

            Throws(delegate { ctx.GenerateReference(GenerateOptions.Grid(0, 0, 7)); }, "STDGEN_STATUS_INVALID_ARGUMENT", "0x0x7", "grid 0x0x7");
            Throws(delegate { ctx.LoadModel(Path.Combine(scratch, "missing.safetensors")); }, "STDGEN_STATUS_IO", "missing.safetensors", "missing model");
            Throws(delegate { new Context(99); }, "STDGEN_STATUS_NO_DEVICE", "99", "device 99");

            // Cancel a default-grid job (seconds on lavapipe) once it is running.
            using (Job job = ctx.SubmitReference(new GenerateOptions()))
            {
                DateTime deadline = DateTime.UtcNow.AddSeconds(60);
                while (job.Poll().Stage == 0 && DateTime.UtcNow < deadline) Thread.Sleep(2);
                job.Cancel();
                Check(job.Wait(30000), "cancelled job did not stop in 30 s");
                JobProgress c = job.Poll();
                Check(c.State == JobState.Cancelled && c.Status == Native.STDGEN_STATUS_CANCELLED, "after cancel: " + c.State + " status " + c.Status);
                Throws(delegate { job.TakeResult(); }, "STDGEN_STATUS_CANCELLED", "", "TakeResult of a cancelled job");
            }
            // Disposing a running job without a progress callback does not wait for it (stdgen_job_release);
            // its thread ends by itself.
            {
                Job running = ctx.SubmitReference(new GenerateOptions());
                DateTime deadline = DateTime.UtcNow.AddSeconds(30);
                while (running.Poll().Stage == 0 && DateTime.UtcNow < deadline) Thread.Sleep(2);
                DateTime t0 = DateTime.UtcNow;
                running.Dispose();
                double ms = (DateTime.UtcNow - t0).TotalMilliseconds;
                Check(ms < 100, "disposing a running job took " + ms + " ms");
                uint threads = 1;
                deadline = DateTime.UtcNow.AddSeconds(60);
                while (DateTime.UtcNow < deadline && Native.stdgen_job_threads(out threads) == 0 && threads != 0) Thread.Sleep(5);
                Check(threads == 0, threads + " job threads still running a minute after the release");
            }
            // Progress callbacks: stages in order ending at (4, 1); on a job, on another thread, and a true return cancels.
            List<uint> stages = new List<uint>();
            float lastFraction = -1;
            GenerateOptions withProgress = small;
            withProgress.Progress = delegate(uint stage, float fraction) { stages.Add(stage); lastFraction = fraction; return false; };
            using (Result r = ctx.GenerateReference(withProgress)) Check(r.LayerCount == 3, "progress run: " + r.LayerCount + " layers");
            bool ordered = stages.Count > 0;
            for (int i = 1; i < stages.Count; i++) ordered &= stages[i - 1] <= stages[i];
            Check(ordered && stages[stages.Count - 1] == 4 && lastFraction == 1, "progress stages " + string.Join(",", stages.ConvertAll(x => x.ToString()).ToArray()) + " last fraction " + lastFraction);
            int mainThread = Thread.CurrentThread.ManagedThreadId, callbackThread = mainThread;
            GenerateOptions cancelling = small;
            cancelling.Progress = delegate(uint stage, float fraction) { callbackThread = Thread.CurrentThread.ManagedThreadId; return stage >= 3; };
            using (Job job = ctx.SubmitReference(cancelling))
            {
                Check(job.Wait(60000), "job cancelled by its callback did not stop");
                Check(job.Poll().State == JobState.Cancelled, "job cancelled by its callback ended " + job.Poll().State);
                Throws(delegate { job.TakeResult(); }, "STDGEN_STATUS_CANCELLED", "", "TakeResult of a job its callback cancelled");
            }
            Check(callbackThread != mainThread, "the job's progress callback ran on the main thread");
            // What native code calls is one static method marked for IL2CPP, not an instance delegate.
            MethodInfo trampoline = typeof(Context).Assembly.GetType("Stdgen.ProgressThunk")
                .GetMethod("Trampoline", BindingFlags.NonPublic | BindingFlags.Static);
            Check(trampoline != null && trampoline.GetCustomAttributes(typeof(MonoPInvokeCallbackAttribute), false).Length == 1,
                  "the progress trampoline is not a static method with [MonoPInvokeCallback]");
            GenerateOptions throwing = small;
            throwing.Progress = delegate(uint stage, float fraction) { throw new InvalidOperationException("from the callback"); };
            Throws(delegate { ctx.GenerateReference(throwing); }, "STDGEN_STATUS_CANCELLED", "from the callback", "a throwing progress callback");
            Console.WriteLine("job finished after " + polls + " polls");
            Picture(ctx, scratch, libDir, repo);
        }
        Native.Check(Native.stdgen_set_log_callback(null, IntPtr.Zero, 1));
        lock (logged)
        {
            foreach (string l in logged) Console.WriteLine("logged " + l);
            // The log path works, and STDGEN_VALIDATION=1 (as bindings/run.sh runs) really turns the layer on.
            string usingDevice = info.Find(m => m.StartsWith("using device"));
            Check(usingDevice != null, "no 'using device' info message (" + info.Count + " info messages)");
            if (Environment.GetEnvironmentVariable("STDGEN_VALIDATION") == "1")
                Check(usingDevice != null && usingDevice.Contains("with validation"), "validation is off: " + usingDevice);
            Check(logged.Count == 0, logged.Count + " error/warning messages logged (validation messages fail the test)");
        }
    }

    // One float32 tensor of a safetensors file (8-byte header length, JSON header, raw little-endian data).
    static float[] ReadTensor(string path, string name, out int[] shape)
    {
        byte[] all = File.ReadAllBytes(path);
        long n = BitConverter.ToInt64(all, 0);
        string header = Encoding.UTF8.GetString(all, 8, (int)n);
        Match m = Regex.Match(header, "\"" + Regex.Escape(name) + "\"\\s*:\\s*\\{([^}]*)\\}");
        if (!m.Success) throw new InvalidDataException(path + ": no tensor " + name);
        string t = m.Groups[1].Value;
        if (!Regex.IsMatch(t, "\"dtype\"\\s*:\\s*\"F32\"")) throw new InvalidDataException(path + ": " + name + " is not F32");
        string[] dims = Regex.Match(t, "\"shape\"\\s*:\\s*\\[([^\\]]*)\\]").Groups[1].Value.Split(',');
        shape = Array.ConvertAll(dims, d => int.Parse(d.Trim()));
        Match o = Regex.Match(t, "\"data_offsets\"\\s*:\\s*\\[\\s*(\\d+)\\s*,\\s*(\\d+)\\s*\\]");
        long start = long.Parse(o.Groups[1].Value), end = long.Parse(o.Groups[2].Value);
        float[] data = new float[(end - start) / 4];
        Buffer.BlockCopy(all, (int)(8 + n + start), data, 0, (int)(end - start));
        return data;
    }

    // Float32 tensors as a safetensors file.
    static void WriteTensors(string path, string[] names, int[][] shapes, float[][] data)
    {
        StringBuilder h = new StringBuilder("{");
        long offset = 0;
        for (int i = 0; i < names.Length; i++)
        {
            long bytes = 4L * data[i].Length;
            h.Append((i > 0 ? "," : "") + "\"" + names[i] + "\":{\"dtype\":\"F32\",\"shape\":[" +
                     string.Join(",", Array.ConvertAll(shapes[i], d => d.ToString())) + "],\"data_offsets\":[" + offset + "," + (offset + bytes) + "]}");
            offset += bytes;
        }
        h.Append("}");
        while (h.Length % 8 != 0) h.Append(' ');
        byte[] header = Encoding.UTF8.GetBytes(h.ToString());
        using (BinaryWriter w = new BinaryWriter(File.Create(path)))
        {
            w.Write((long)header.Length);
            w.Write(header);
            foreach (float[] d in data)
            {
                byte[] b = new byte[4 * d.Length];
                Buffer.BlockCopy(d, 0, b, 0, b.Length);
                w.Write(b);
            }
        }
    }

    static void CopyTree(string src, string dst, string skipExtension)
    {
        Directory.CreateDirectory(dst);
        foreach (string f in Directory.GetFiles(src))
            if (Path.GetExtension(f) != skipExtension) File.Copy(f, Path.Combine(dst, Path.GetFileName(f)));
        foreach (string d in Directory.GetDirectories(src)) CopyTree(d, Path.Combine(dst, Path.GetFileName(d)), skipExtension);
    }

    // Runs the stdgen CLI; false (and a FAIL line with its stderr) when it fails.
    static bool Cli(string exe, params string[] args)
    {
        ProcessStartInfo si = new ProcessStartInfo(exe, string.Join(" ", Array.ConvertAll(args, a => "\"" + a + "\"")));
        si.UseShellExecute = false;
        si.RedirectStandardError = true;
        si.RedirectStandardOutput = true;
        using (Process p = Process.Start(si))
        {
            string err = p.StandardError.ReadToEnd();
            p.StandardOutput.ReadToEnd();
            p.WaitForExit();
            Check(p.ExitCode == 0, "stdgen " + string.Join(" ", args) + ": exit " + p.ExitCode + ": " + err);
            return p.ExitCode == 0;
        }
    }

    static void CheckImage(ImageData a, int w, int h, string what)
    {
        Check(a.Width == w && a.Height == h && a.Format == PixelFormat.Rgba8 && a.Pixels.Length == 4 * w * h,
              what + ": " + a.Width + "x" + a.Height + " " + a.Format + ", " + a.Pixels.Length + " bytes");
        bool opaque = true;
        byte lo = 255, hi = 0;
        for (int i = 0; i + 3 < a.Pixels.Length; i += 4)
        {
            opaque &= a.Pixels[i + 3] == 255;
            for (int c = 0; c < 3; c++) { lo = Math.Min(lo, a.Pixels[i + c]); hi = Math.Max(hi, a.Pixels[i + c]); }
        }
        Check(opaque, what + ": not opaque");
        Check(lo != hi, what + ": constant (" + lo + ")");
    }

    // A character from one picture on the repository's tiny golden pipelines (random weights), converted here
    // by the stdgen CLI beside the library: one denoising step each at 64 x 64 (a tiny multi-view UNet forward
    // is ~10 s on lavapipe), one run cancelled from its callback, and the refusals.
    static void Picture(Context ctx, string scratch, string libDir, string repo)
    {
        DateTime started = DateTime.UtcNow;
        string golden = Path.Combine(repo, Path.Combine("tests", Path.Combine("data", "golden")));
        string cli = Path.Combine(libDir, "stdgen");
        string dir = Path.Combine(scratch, "picture");
        if (Directory.Exists(dir)) Directory.Delete(dir, true);
        // mv_tiny lacks stdgen's prompt embeddings file: written from the golden case's prompt stand-ins (the
        // normal branch's six rows, then the colour branch's), as tests/support/diffusion.rs does.
        string mvSrc = Path.Combine(dir, "mv_src");
        CopyTree(Path.Combine(golden, "mv_tiny"), mvSrc, ".bin");
        int[] ps;
        float[] prompts = ReadTensor(Path.Combine(golden, Path.Combine("mv_tiny", "case.safetensors")), "pipe_prompt_embeds", out ps);
        int half = prompts.Length / 2;
        float[] normal = new float[half], colour = new float[half];
        Array.Copy(prompts, 0, normal, 0, half);
        Array.Copy(prompts, half, colour, 0, half);
        int[] branch = { ps[0] / 2, ps[1], ps[2] };
        WriteTensors(Path.Combine(mvSrc, "prompt_embeds.safetensors"), new[] { "normal_embeds", "clr_embeds" }, new[] { branch, branch }, new[] { normal, colour });
        string mvDir = Path.Combine(dir, "mv"), canonDir = Path.Combine(dir, "canon"), slrm = Path.Combine(dir, "slrm.safetensors");
        string slrmGolden = Path.Combine(golden, "slrm_tiny");
        if (!Cli(cli, "convert", "--stage", "multiview", mvSrc, mvDir)) return;
        if (!Cli(cli, "convert", "--stage", "canonicalize", Path.Combine(golden, "canon_tiny"), canonDir)) return;
        if (!Cli(cli, "convert", "--config", Path.Combine(slrmGolden, "config.json"), Path.Combine(slrmGolden, "weights.pth"), slrm)) return;

        // The golden canonicalization input (3 x 128 x 64 floats) on a transparent border: 80 x 150 RGBA.
        int[] shape;
        float[] img = ReadTensor(Path.Combine(golden, Path.Combine("canon_tiny", "case.safetensors")), "image", out shape);
        const int pw = 80, ph = 150;
        byte[] px = new byte[4 * pw * ph];
        for (int y = 0; y < 128; y++)
            for (int x = 0; x < 64; x++)
            {
                int o = 4 * ((y + 9) * pw + x + 8);
                for (int c = 0; c < 3; c++) px[o + c] = (byte)Math.Round(img[(c * 128 + y) * 64 + x] * 255.0);
                px[o + 3] = 255;
            }
        ImageData picture = new ImageData(pw, ph, PixelFormat.Rgba8, px);
        PictureOptions po = new PictureOptions();
        po.Steps = 1;
        po.Seed = 11;
        po.CanonicalizeHeight = po.CanonicalizeWidth = po.MultiviewHeight = po.MultiviewWidth = 64;
        GenerateOptions go = GenerateOptions.Grid(16, 16, 24);
        go.Layers = Native.STDGEN_LAYER_BODY;

        using (Model model = ctx.LoadModel(slrm))
        using (DiffusionModel canon = new DiffusionModel(ctx, canonDir, DiffusionKind.Canonicalize))
        using (DiffusionModel mv = ctx.LoadDiffusion(mvDir, DiffusionKind.Multiview, WeightPrecision.Float16))
        {
            Check(canon.Kind == DiffusionKind.Canonicalize && canon.Precision == WeightPrecision.Stored
                && mv.Kind == DiffusionKind.Multiview && mv.Precision == WeightPrecision.Float16, "DiffusionModel kind/precision");
            using (DiffusionModel wide = ctx.LoadDiffusion(mvDir, DiffusionKind.Multiview, WeightPrecision.Float32))
                Check(wide.Precision == WeightPrecision.Float32, "DiffusionModel float32");
            Throws(delegate { ctx.LoadDiffusion(mvDir, DiffusionKind.Multiview, (WeightPrecision)3).Dispose(); },
                "STDGEN_STATUS_INVALID_ARGUMENT", "precision = 3", "LoadDiffusion precision 3");
            List<Stage> stages = new List<Stage>();
            List<float> fractions = new List<float>();
            GenerateOptions watched = go;
            watched.Progress = delegate(uint stage, float fraction) { stages.Add((Stage)stage); fractions.Add(fraction); return false; };
            PictureImages images;
            using (Result r = ctx.GenerateFromPicture(model, mv, picture, canon, po, watched))
            {
                string seen = string.Join(",", stages.ConvertAll(x => x.ToString()).ToArray());
                // One canonicalization step, one multi-view step, then the network and extraction.
                Check(stages.Count > 3 && stages[0] == Stage.Canonicalize && fractions[0] == 1 && stages[1] == Stage.Multiview && fractions[1] == 1, "picture progress " + seen);
                Check(stages.Contains(Stage.Network) && stages[stages.Count - 1] == Stage.Extract && fractions[fractions.Count - 1] == 1, "picture progress ends " + seen);
                for (int i = 3; i < stages.Count; i++) Check(stages[i] >= stages[i - 1] && stages[i] <= Stage.Extract, "picture progress out of order: " + seen);
                Check(r.LayerCount == 1 && r.Layer(0).Name == "body", "picture result: " + r.LayerCount + " layers");
                images = r.PictureImages();
                Check(images.Normals.Length == 6 && images.Colors.Length == 6, "picture images: " + images.Normals.Length + " normal, " + images.Colors.Length + " colour views");
                CheckImage(images.APose, 64, 64, "A-pose image");
                for (int i = 0; i < 6; i++)
                {
                    CheckImage(images.Normals[i], 64, 64, "normal view " + i);
                    CheckImage(images.Colors[i], 64, 64, "colour view " + i);
                }
                ImageData again = r.PictureImage(PictureImageKind.Color, 5);
                Check(Convert.ToBase64String(again.Pixels) == Convert.ToBase64String(images.Colors[5].Pixels), "PictureImage(Color, 5) differs from PictureImages().Colors[5]");
                Check(Convert.ToBase64String(images.Normals[0].Pixels) != Convert.ToBase64String(images.Colors[0].Pixels), "normal view 0 equals colour view 0");
                Throws(delegate { r.PictureImage(PictureImageKind.Color, 6); }, "STDGEN_STATUS_INVALID_ARGUMENT", "index = 6", "PictureImage(Color, 6)");
                Throws(delegate { r.PictureImage(PictureImageKind.APose, 1); }, "STDGEN_STATUS_INVALID_ARGUMENT", "index = 1", "PictureImage(APose, 1)");
                Throws(delegate { r.PictureImage(PictureImageKind.Normal, -1); }, "STDGEN_STATUS_INVALID_ARGUMENT", "-1", "PictureImage(Normal, -1)");
            }
            // Copied out: the images outlive their result.
            CheckImage(images.Colors[0], 64, 64, "colour view 0 after Dispose");
            using (Result reference = ctx.GenerateReference(go))
                Throws(delegate { reference.PictureImage(PictureImageKind.APose); }, "STDGEN_STATUS_INVALID_ARGUMENT", "not generated from a picture", "PictureImage of a reference result");

            // The same as a job, polled like a game loop would: the picture is copied at submit (overwriting
            // it afterwards changes nothing), the poll sees a diffusion stage, the result keeps the images.
            byte[] copy = (byte[])picture.Pixels.Clone();
            ImageData moving = new ImageData(picture.Width, picture.Height, picture.Format, copy);
            List<Stage> jobStages = new List<Stage>();
            GenerateOptions onJob = go;
            onJob.Progress = delegate(uint stage, float fraction) { lock (jobStages) jobStages.Add((Stage)stage); return false; };
            using (Job job = ctx.SubmitPicture(model, mv, moving, canon, po, onJob))
            {
                Array.Clear(copy, 0, copy.Length);
                Check(job.Wait(), "picture job did not finish");
                JobProgress jp = job.Poll();
                Check(jp.State == JobState.Done && jp.Status == 0, "picture job ended " + jp.State + " status " + jp.Status);
                using (Result r = job.TakeResult())
                {
                    CheckImage(r.PictureImage(PictureImageKind.APose, 0), 64, 64, "job A-pose image");
                    CheckImage(r.PictureImage(PictureImageKind.Normal, 5), 64, 64, "job normal view 5");
                }
            }
            lock (jobStages)
                Check(jobStages.Count > 3 && jobStages[0] == Stage.Canonicalize && jobStages[1] == Stage.Multiview,
                    "picture job progress " + string.Join(",", jobStages.ConvertAll(x => x.ToString()).ToArray()));
            Throws(delegate { ctx.SubmitPicture(model, canon, picture, mv, po, go); }, "STDGEN_STATUS_INVALID_ARGUMENT",
                "multiview is a canonicalization pipeline", "SubmitPicture with swapped pipelines");

            // Cancelled from the callback after the first canonicalization step: no multi-view step runs.
            List<Stage> cancelled = new List<Stage>();
            GenerateOptions stop = go;
            stop.Progress = delegate(uint stage, float fraction) { cancelled.Add((Stage)stage); return true; };
            PictureOptions two = po;
            two.Steps = 2;
            Throws(delegate { ctx.GenerateFromPicture(model, mv, picture, canon, two, stop); }, "STDGEN_STATUS_CANCELLED", "", "a picture run its callback cancels");
            Check(cancelled.Count == 1 && cancelled[0] == Stage.Canonicalize, "cancelled run reported " + string.Join(",", cancelled.ConvertAll(x => x.ToString()).ToArray()));

            // Bad input: the library's message names the value.
            string inv = "STDGEN_STATUS_INVALID_ARGUMENT";
            Throws(delegate { new DiffusionModel(ctx, canonDir, DiffusionKind.Multiview); }, inv, "multi-view pipeline folder " + canonDir + ": missing component", "a canonicalization folder as multi-view");
            Throws(delegate { ctx.LoadDiffusion(mvDir, DiffusionKind.Canonicalize); }, inv, "canonicalization pipeline folder " + mvDir + ": missing component", "a multi-view folder as canonicalization");
            string missing = Path.Combine(scratch, "no-such-pipeline");
            Throws(delegate { ctx.LoadDiffusion(missing, DiffusionKind.Multiview); }, inv, missing, "a missing pipeline folder");
            Throws(delegate { ctx.LoadDiffusion(mvDir, (DiffusionKind)9); }, inv, "desc.kind = 9", "diffusion kind 9");
            List<Stage> none = new List<Stage>();
            GenerateOptions quiet = go;
            quiet.Progress = delegate(uint stage, float fraction) { none.Add((Stage)stage); return false; };
            Throws(delegate { ctx.GenerateFromPicture(model, mv, new ImageData(0, 0, PixelFormat.Rgba8, new byte[0]), canon, po, quiet); }, inv, "zero size (0x0)", "a picture of size 0");
            Throws(delegate { ctx.GenerateFromPicture(model, mv, new ImageData(7, 0, PixelFormat.Rgb8, new byte[0]), null, po, quiet); }, inv, "7x0", "a picture of size 7x0");
            Throws(delegate { new ImageData(80, 150, PixelFormat.Rgba8, new byte[10]); }, inv, "10 bytes", "ImageData with too few bytes");
            Throws(delegate { ctx.GenerateFromPicture(model, canon, picture, mv, po, quiet); }, inv, "multiview is a canonicalization pipeline", "swapped pipelines");
            PictureOptions absurd = po;
            absurd.Steps = 5000;
            Throws(delegate { ctx.GenerateFromPicture(model, mv, picture, canon, absurd, quiet); }, inv, "steps is 5000", "5000 steps");
            PictureOptions odd = po;
            odd.MultiviewHeight = 100;
            Throws(delegate { ctx.GenerateFromPicture(model, mv, picture, canon, odd, quiet); }, inv, "100x64", "a multi-view height of 100");
            Check(none.Count == 0, "refused picture runs reported progress");
        }
        Console.WriteLine("picture: conversions, loads, one generation, one cancelled run and refusals in " + (DateTime.UtcNow - started).TotalSeconds.ToString("F1") + " s");
    }

    // A textured character (ABI 2.1 fields): every layer's texture indices point at RGBA8 views of the asked size.
    static void Textures()
    {
        GenerateOptions o = GenerateOptions.Grid(32, 32, 48);
        o.Layers = Native.STDGEN_LAYER_BODY | Native.STDGEN_LAYER_HAIR;
        o.TextureSize = 256;
        using (Context ctx = new Context())
        using (Result r = ctx.GenerateReference(o))
        {
            // Base colour and normal map per layer, then the iris and brow/lash layers when the face was found.
            Check(r.TextureCount == 2 * r.LayerCount || r.TextureCount == 2 * r.LayerCount + 3, "textures " + r.TextureCount + " for " + r.LayerCount + " layers");
            for (int i = 0; i < r.LayerCount; i++)
            {
                Native.stdgen_layer_view v = r.View(i);
                Check(v.has_textures == 1 && v.tangents != IntPtr.Zero && v.weld != IntPtr.Zero, "layer " + i + " has textures, tangents and a weld array");
                Native.stdgen_texture_view b = r.Texture((int)v.base_color_texture);
                Native.stdgen_texture_view n = r.Texture((int)v.normal_texture);
                Check(b.width == 256 && b.height == 256 && b.row_stride == 1024 && b.layer == i, "base colour view of layer " + i);
                Check(b.kind == Native.STDGEN_TEXTURE_BASE_COLOR && b.color_space == Native.STDGEN_COLOR_SPACE_SRGB, "base colour kind/colour space");
                Check(n.kind == Native.STDGEN_TEXTURE_NORMAL && n.color_space == Native.STDGEN_COLOR_SPACE_LINEAR, "normal map kind/colour space");
                byte[] px = new byte[4];
                Marshal.Copy(b.pixels, px, 0, 4);
                Check(px[3] == 255, "base colour texel 0 is opaque");
            }
            Throws(delegate { r.Texture(r.TextureCount); }, "STDGEN_STATUS_INVALID_ARGUMENT", "out of range", "texture index past the end");
        }
    }

    static int Main(string[] args)
    {
        if (args.Length != 4)
        {
            Console.WriteLine("FAIL: usage: Test.exe <layout.txt> <scratch dir> <library folder> <repository root>");
            return 2;
        }
        try
        {
            CheckLayout(args[0]);
            CheckConstants(Path.Combine(args[3], "include", "stdgen.h"));
            Run(args[1], args[2], args[3]);
            Textures();
        }
        catch (Exception e)
        {
            Check(false, "unexpected exception: " + e);
        }
        if (failures != 0)
        {
            Console.WriteLine("FAIL: " + failures + " of " + checks + " checks failed");
            return 1;
        }
        Console.WriteLine("PASS: C# bindings: " + checks + " checks (struct layouts, job, copy-out, errors, GLB, picture)");
        return 0;
    }
}
