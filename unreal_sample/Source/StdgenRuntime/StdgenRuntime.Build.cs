// The StdgenRuntime module: UStdgenCharacterComponent and the engine-independent StdgenMeshBuilder.h.
// Not called "Stdgen": UnrealBuildTool would define STDGEN_API as this module's export macro, the name
// stdgen.h uses for the C library's import/visibility macro (on Windows the C functions would be declared
// dllexport here).
// Not compiled in stdgen's CI (no Unreal Engine there); StdgenMeshBuilder.h is (tools/engines/run.sh).
using UnrealBuildTool;

public class StdgenRuntime : ModuleRules
{
	public StdgenRuntime(ReadOnlyTargetRules Target) : base(Target)
	{
		PCHUsage = PCHUsageMode.UseExplicitOrSharedPCHs;
		CppStandard = CppStandardVersion.Cpp17;

		PublicDependencyModuleNames.AddRange(new string[]
		{
			"Core",
			"CoreUObject",
			"Engine",
			"ProceduralMeshComponent",
		});

		// stdgen.h, libstdgen.so / stdgen.dll: the External module in Source/ThirdParty/stdgen.
		PublicDependencyModuleNames.Add("StdgenLibrary");
	}
}
