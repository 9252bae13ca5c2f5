// A stand-in for the few UnityEngine members the sample uses, with the signatures Unity documents
// (2021.3), so that mcs can type-check Samples~/CharacterDemo/StdgenCharacter.cs against the real
// bindings in CI. It checks the sample's use of stdgen's C# API; it is not Unity, and says nothing about
// how Unity runs the sample. Never shipped in the package (it lives outside com.stdgen.sdk/).
namespace UnityEngine
{
    public class Object { public string name; }
    public class Material : Object { }
    public class Component : Object { public Transform transform { get { return null; } } }
    public class Behaviour : Component { public bool enabled; }
    public class MonoBehaviour : Behaviour { }
    public class Transform : Component { public void SetParent(Transform parent, bool worldPositionStays) { } }
    public class Renderer : Component { public Material sharedMaterial; }
    public class MeshRenderer : Renderer { }
    public class MeshFilter : Component { public Mesh sharedMesh; }
    public sealed class GameObject : Object
    {
        public GameObject(string name) { this.name = name; }
        public Transform transform { get { return null; } }
        public T AddComponent<T>() where T : Component, new() { return new T(); }
    }
    public struct Vector3 { public float x, y, z; public Vector3(float x, float y, float z) { this.x = x; this.y = y; this.z = z; } }
    public struct Color { public float r, g, b, a; public Color(float r, float g, float b, float a) { this.r = r; this.g = g; this.b = b; this.a = a; } }
    public sealed class Mesh : Object
    {
        public Rendering.IndexFormat indexFormat;
        public void SetVertices(Vector3[] inVertices) { }
        public void SetNormals(Vector3[] inNormals) { }
        public void SetColors(Color[] inColors) { }
        public void SetTriangles(int[] triangles, int submesh) { }
        public void RecalculateBounds() { }
    }
    public static class Debug { public static void LogError(object message) { } }
    [System.AttributeUsage(System.AttributeTargets.Field)]
    public class TooltipAttribute : System.Attribute { public TooltipAttribute(string tooltip) { } }
}

namespace UnityEngine.Rendering
{
    public enum IndexFormat { UInt16 = 0, UInt32 = 1 }
}
