// Generates stdgen's reference character on a job without blocking the game loop: Start() submits it,
// Update() polls it once per frame, and when it is done one child GameObject with a Mesh is built per
// layer (body, cloth, hair). Not compiled in stdgen's CI (no Unity there); the bindings it uses are
// (bindings/csharp, tested under Mono).
using System.Collections.Generic;
using Stdgen;
using UnityEngine;

public class StdgenCharacter : MonoBehaviour
{
    [Tooltip("Grid cubes along x, y, z; small grids generate in seconds even on a CPU device.")]
    public int gridX = 64, gridY = 64, gridZ = 96;

    [Tooltip("Material for every layer; one that shows vertex colours shows the character's colours.")]
    public Material material;

    /// <summary>The job's stage (1..4) and the fraction of it done, for a progress bar.</summary>
    public uint Stage { get; private set; }
    public float Fraction { get; private set; }

    Context context;
    Job job;
    readonly List<GameObject> layers = new List<GameObject>();

    void Start()
    {
        try
        {
            context = new Context();
            job = context.SubmitReference(GenerateOptions.Grid((uint)gridX, (uint)gridY, (uint)gridZ));
        }
        catch (StdgenException e)
        {
            Debug.LogError("stdgen: " + e.Message);
            enabled = false;
        }
    }

    void Update()
    {
        if (job == null) return;
        JobProgress p = job.Poll();  // never blocks
        Stage = p.Stage;
        Fraction = p.Fraction;
        if (!p.Finished) return;
        try
        {
            using (Result result = job.TakeResult()) Build(result);
        }
        catch (StdgenException e)
        {
            Debug.LogError("stdgen: generation ended with " + e.Message);
        }
        finally
        {
            job.Dispose();
            job = null;
        }
    }

    void Build(Result result)
    {
        for (int i = 0; i < result.LayerCount; i++)
        {
            // glTF's frame (Y up, metres, right-handed) -> Unity's (Y up, metres, left-handed): mirror x.
            // The mirror leaves the picture on screen as it was, so the counter-clockwise front faces must
            // become clockwise ones, Unity's front faces: ask stdgen for Winding.Cw.
            MeshData m = result.CopyLayer(i, Frame.Gltf, Winding.Cw, Stdgen.IndexFormat.U32);
            if (m.VertexCount == 0) continue;  // a layer the field had nothing of
            Vector3[] positions = new Vector3[m.VertexCount];
            Vector3[] normals = new Vector3[m.VertexCount];
            Color[] colors = new Color[m.VertexCount];
            for (int v = 0; v < m.VertexCount; v++)
            {
                positions[v] = new Vector3(-m.Positions[3 * v], m.Positions[3 * v + 1], m.Positions[3 * v + 2]);
                normals[v] = new Vector3(-m.Normals[3 * v], m.Normals[3 * v + 1], m.Normals[3 * v + 2]);
                colors[v] = new Color(m.Colors[4 * v], m.Colors[4 * v + 1], m.Colors[4 * v + 2], m.Colors[4 * v + 3]);
            }
            int[] triangles = new int[m.IndexCount];
            for (int t = 0; t < triangles.Length; t++) triangles[t] = (int)m.Indices32[t];

            Mesh mesh = new Mesh();
            mesh.name = m.Name;
            mesh.indexFormat = m.VertexCount > 65535
                ? UnityEngine.Rendering.IndexFormat.UInt32
                : UnityEngine.Rendering.IndexFormat.UInt16;
            mesh.SetVertices(positions);
            mesh.SetNormals(normals);
            mesh.SetColors(colors);
            mesh.SetTriangles(triangles, 0);
            mesh.RecalculateBounds();

            GameObject go = new GameObject(m.Name);
            go.transform.SetParent(transform, false);
            go.AddComponent<MeshFilter>().sharedMesh = mesh;
            go.AddComponent<MeshRenderer>().sharedMaterial = material;
            layers.Add(go);
        }
    }

    void OnDestroy()
    {
        if (job != null) job.Dispose();  // cancels a running job
        if (context != null) context.Dispose();
    }
}
