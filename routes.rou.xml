<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14 09:28:25.533976 by Eclipse SUMO randomTrips.py v1.28.0
<configuration>
    <net-file value="/tmp/fpcache/grid-54b8bc2f1066/net.net.xml"/>
    <output-trip-file value="/tmp/flowplan-job0-25qi6hqn/ped.trips.xml"/>
    <persons value="True"/>
    <prefix value="ped"/>
    <trip-attributes value="type=&quot;ped&quot;"/>
    <seed value="95476"/>
    <min-distance value="80.0"/>
    <end value="382.1"/>
    <period value="2.0"/>
</configuration>
-->

<!-- generated on 2026-12-14T09:28:25.517336+00:00 by Eclipse SUMO duarouter 1.28.0
<duarouterConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/duarouterConfiguration.xsd">

    <input>
        <net-file value="/tmp/fpcache/grid-54b8bc2f1066/net.net.xml"/>
        <route-files value="/tmp/flowplan-job0-25qi6hqn/ped.trips.xml"/>
    </input>

    <output>
        <output-file value="routes.rou.xml"/>
        <alternatives-output value="NUL"/>
    </output>

    <report>
        <no-warnings value="true"/>
        <ignore-errors value="true"/>
        <no-step-log value="true"/>
    </report>

</duarouterConfiguration>
-->

<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <person id="ped0" type="ped" depart="0.00">
        <walk edges="C1C2 D1C1 D0D1 D0right0"/>
    </person>
    <person id="ped1" type="ped" depart="2.00">
        <walk edges="A2B2 B2B1 B1B0 B0bottom1"/>
    </person>
    <person id="ped2" type="ped" depart="4.00">
        <walk edges="left3A3 A2A3 A2B2 B1B2 C1B1 D1C1"/>
    </person>
    <person id="ped3" type="ped" depart="6.00">
        <walk edges="A3A2 A2A1 A0A1 A0B0"/>
    </person>
    <person id="ped4" type="ped" depart="8.00">
        <walk edges="A2A1 A2A3 B3A3 top1B3"/>
    </person>
    <person id="ped5" type="ped" depart="10.00">
        <walk edges="A1A2 B1A1 B2B1"/>
    </person>
    <person id="ped6" type="ped" depart="12.00">
        <walk edges="D3right3 C3D3 B3C3"/>
    </person>
    <person id="ped7" type="ped" depart="14.00">
        <walk edges="C2C3 B2C2 B1B2 B1A1"/>
    </person>
    <person id="ped8" type="ped" depart="16.00">
        <walk edges="B2C2 B1B2 B1C1 C1C0 C0bottom2"/>
    </person>
    <person id="ped9" type="ped" depart="18.00">
        <walk edges="D3D2 C3D3 C3C2"/>
    </person>
    <person id="ped10" type="ped" depart="20.00">
        <walk edges="bottom1B0 B0B1 B1C1 C2C1 C2C3 C3D3 top3D3"/>
    </person>
    <person id="ped11" type="ped" depart="22.00">
        <walk edges="B0bottom1 B0C0 C0C1 C1D1"/>
    </person>
    <person id="ped12" type="ped" depart="24.00">
        <walk edges="C2D2 C2C1 C1B1"/>
    </person>
    <person id="ped13" type="ped" depart="26.00">
        <walk edges="top2C3 C3C2 C2D2 D2right2"/>
    </person>
    <person id="ped14" type="ped" depart="28.00">
        <walk edges="B0bottom1 B1B0 B2B1 B2A2 A2A3"/>
    </person>
    <person id="ped15" type="ped" depart="30.00">
        <walk edges="D2D3 C2D2 C2C1 B1C1 B1B0 B0bottom1"/>
    </person>
    <person id="ped16" type="ped" depart="32.00">
        <walk edges="A3left3 B3A3 B3B2 B1B2 C1B1 C1D1"/>
    </person>
    <person id="ped17" type="ped" depart="34.00">
        <walk edges="top0A3 B3A3 B2B3"/>
    </person>
    <person id="ped18" type="ped" depart="36.00">
        <walk edges="B2C2 C2D2 D2D1 D0D1 bottom3D0"/>
    </person>
    <person id="ped19" type="ped" depart="38.00">
        <walk edges="right1D1 D1C1 C1B1"/>
    </person>
    <person id="ped20" type="ped" depart="40.00">
        <walk edges="A3B3 B3B2 B2B1 B1B0 B0bottom1"/>
    </person>
    <person id="ped21" type="ped" depart="42.00">
        <walk edges="right0D0 D1D0 D1C1 C1B1"/>
    </person>
    <person id="ped22" type="ped" depart="44.00">
        <walk edges="B1B2 B2B3"/>
    </person>
    <person id="ped23" type="ped" depart="46.00">
        <walk edges="D3D2 D2D1 D1D0 D0C0"/>
    </person>
    <person id="ped24" type="ped" depart="48.00">
        <walk edges="top3D3 D3D2 D2D1 D1D0 D0C0"/>
    </person>
    <person id="ped25" type="ped" depart="50.00">
        <walk edges="B2B3 B1B2 C1B1 D1C1 right1D1"/>
    </person>
    <person id="ped26" type="ped" depart="52.00">
        <walk edges="D3C3 C2C3 C2C1 B1C1 B1B0 A0B0"/>
    </person>
    <person id="ped27" type="ped" depart="54.00">
        <walk edges="C2C1 C2D2 D3D2"/>
    </person>
    <person id="ped28" type="ped" depart="56.00">
        <walk edges="C2C1 D2C2"/>
    </person>
    <person id="ped29" type="ped" depart="58.00">
        <walk edges="A0A1 A2A1 left2A2"/>
    </person>
    <person id="ped30" type="ped" depart="60.00">
        <walk edges="D0right0 C0D0 B0C0"/>
    </person>
    <person id="ped31" type="ped" depart="62.00">
        <walk edges="top2C3 D3C3 D2D3"/>
    </person>
    <person id="ped32" type="ped" depart="64.00">
        <walk edges="left1A1 A2A1 A2left2"/>
    </person>
    <person id="ped33" type="ped" depart="66.00">
        <walk edges="B2A2 A2A1 A1left1"/>
    </person>
    <person id="ped34" type="ped" depart="68.00">
        <walk edges="bottom0A0 A0B0"/>
    </person>
    <person id="ped35" type="ped" depart="70.00">
        <walk edges="B2C2 B1B2 B1B0 B0A0 A0bottom0"/>
    </person>
    <person id="ped36" type="ped" depart="72.00">
        <walk edges="B0A0 B0B1 B1C1 C1D1"/>
    </person>
    <person id="ped37" type="ped" depart="74.00">
        <walk edges="C2C1 C2D2 D1D2"/>
    </person>
    <person id="ped38" type="ped" depart="76.00">
        <walk edges="C2B2 C2D2 D2D1 D1D0 D0right0"/>
    </person>
    <person id="ped39" type="ped" depart="78.00">
        <walk edges="D0D1 D0C0 C0B0 B0A0 A1A0"/>
    </person>
    <person id="ped40" type="ped" depart="80.00">
        <walk edges="bottom3D0 C0D0 B0C0 A0B0 A0bottom0"/>
    </person>
    <person id="ped41" type="ped" depart="82.00">
        <walk edges="A0left0 B0A0 C0B0 C0C1"/>
    </person>
    <person id="ped42" type="ped" depart="84.00">
        <walk edges="D1D2 D1D0 D0C0"/>
    </person>
    <person id="ped43" type="ped" depart="86.00">
        <walk edges="C3D3 D3D2 D2right2"/>
    </person>
    <person id="ped44" type="ped" depart="88.00">
        <walk edges="B3C3 B2B3 B2A2 A1A2"/>
    </person>
    <person id="ped45" type="ped" depart="90.00">
        <walk edges="B2C2 B1B2 A1B1"/>
    </person>
    <person id="ped46" type="ped" depart="92.00">
        <walk edges="D0bottom3 D1D0 D1C1 C1B1 B1B2 B3B2"/>
    </person>
    <person id="ped47" type="ped" depart="94.00">
        <walk edges="A3B3 B3B2 B1B2 C1B1"/>
    </person>
    <person id="ped48" type="ped" depart="96.00">
        <walk edges="D1D0 C1D1 B1C1 A1B1 A1A0"/>
    </person>
    <person id="ped49" type="ped" depart="98.00">
        <walk edges="top0A3 B3A3 B3B2 B1B2 C1B1 C1D1 D1D0 D0right0"/>
    </person>
    <person id="ped50" type="ped" depart="100.00">
        <walk edges="A3A2 A2A1 A0A1 B0A0"/>
    </person>
    <person id="ped51" type="ped" depart="102.00">
        <walk edges="D1D0 D1C1 C1B1 B1A1 A1A2"/>
    </person>
    <person id="ped52" type="ped" depart="104.00">
        <walk edges="C1D1 C1B1 B1B2 B3B2 B3A3 top0A3"/>
    </person>
    <person id="ped53" type="ped" depart="106.00">
        <walk edges="right0D0 D1D0 D1C1 C1B1 B1B2 A2B2"/>
    </person>
    <person id="ped54" type="ped" depart="108.00">
        <walk edges="D0D1 C0D0 B0C0 B0bottom1"/>
    </person>
    <person id="ped55" type="ped" depart="110.00">
        <walk edges="B0bottom1 B0B1 B1B2 B2C2 D2C2 D3D2"/>
    </person>
    <person id="ped56" type="ped" depart="112.00">
        <walk edges="C1D1 D0D1 D0right0"/>
    </person>
    <person id="ped57" type="ped" depart="114.00">
        <walk edges="bottom2C0 C0C1 C1D1 D1D2 D2D3 right3D3"/>
    </person>
    <person id="ped58" type="ped" depart="116.00">
        <walk edges="D0bottom3 C0D0 B0C0 B0A0 A1A0"/>
    </person>
    <person id="ped59" type="ped" depart="118.00">
        <walk edges="C2C1 B2C2 B3B2"/>
    </person>
    <person id="ped60" type="ped" depart="120.00">
        <walk edges="right0D0 D1D0 D1C1 C1B1 B1B2"/>
    </person>
    <person id="ped61" type="ped" depart="122.00">
        <walk edges="D2D3 D3C3 C3B3 B3A3 A3left3"/>
    </person>
    <person id="ped62" type="ped" depart="124.00">
        <walk edges="A2A3 A2A1 left1A1"/>
    </person>
    <person id="ped63" type="ped" depart="126.00">
        <walk edges="A1A2 B1A1 C1B1 C0C1 D0C0 D0bottom3"/>
    </person>
    <person id="ped64" type="ped" depart="128.00">
        <walk edges="C2B2 B1B2 B0B1 B0A0 bottom0A0"/>
    </person>
    <person id="ped65" type="ped" depart="130.00">
        <walk edges="C1C0 C1B1 B1B2 B3B2 B3A3 A3left3"/>
    </person>
    <person id="ped66" type="ped" depart="132.00">
        <walk edges="A1A0 A2A1"/>
    </person>
    <person id="ped67" type="ped" depart="134.00">
        <walk edges="A1A0 A1B1 B1C1 C1C0"/>
    </person>
    <person id="ped68" type="ped" depart="136.00">
        <walk edges="C0C1 C1B1 B1B2 A2B2 left2A2"/>
    </person>
    <person id="ped69" type="ped" depart="138.00">
        <walk edges="C1C0 B1C1 A1B1 left1A1"/>
    </person>
    <person id="ped70" type="ped" depart="140.00">
        <walk edges="B0A0 A0A1 A2A1 A3A2 left3A3"/>
    </person>
    <person id="ped71" type="ped" depart="142.00">
        <walk edges="right3D3 D2D3 C2D2 B2C2 A2B2 A2A1"/>
    </person>
    <person id="ped72" type="ped" depart="144.00">
        <walk edges="C0B0 B1B0 B1A1"/>
    </person>
    <person id="ped73" type="ped" depart="146.00">
        <walk edges="C1C0 C0B0"/>
    </person>
    <person id="ped74" type="ped" depart="148.00">
        <walk edges="A1A0 A1B1 B1C1 C1C2"/>
    </person>
    <person id="ped75" type="ped" depart="150.00">
        <walk edges="D2D3 C2D2 C2C1 B1C1 B0B1 bottom1B0"/>
    </person>
    <person id="ped76" type="ped" depart="152.00">
        <walk edges="C1B1 A1B1"/>
    </person>
    <person id="ped77" type="ped" depart="154.00">
        <walk edges="right1D1 D2D1 C2D2"/>
    </person>
    <person id="ped78" type="ped" depart="156.00">
        <walk edges="B0A0 B1B0 A1B1"/>
    </person>
    <person id="ped79" type="ped" depart="158.00">
        <walk edges="C3D3 C3C2 C2B2"/>
    </person>
    <person id="ped80" type="ped" depart="160.00">
        <walk edges="right1D1 D2D1 D3D2 top3D3"/>
    </person>
    <person id="ped81" type="ped" depart="162.00">
        <walk edges="D0bottom3 D1D0 D1C1 C1C2"/>
    </person>
    <person id="ped82" type="ped" depart="164.00">
        <walk edges="B2A2 B3B2 C3B3 D3C3"/>
    </person>
    <person id="ped83" type="ped" depart="166.00">
        <walk edges="D0bottom3 C0D0 B0C0 A0B0 left0A0"/>
    </person>
    <person id="ped84" type="ped" depart="168.00">
        <walk edges="A1A2 B1A1 C1B1 C1D1 D1D0"/>
    </person>
    <person id="ped85" type="ped" depart="170.00">
        <walk edges="B2B1 B1B0"/>
    </person>
    <person id="ped86" type="ped" depart="172.00">
        <walk edges="C2D2 C2C3 C3D3"/>
    </person>
    <person id="ped87" type="ped" depart="174.00">
        <walk edges="A2A3 A3left3"/>
    </person>
    <person id="ped88" type="ped" depart="176.00">
        <walk edges="left0A0 B0A0 B1B0 B1B2 B2C2 C2D2 D2D3 D3right3"/>
    </person>
    <person id="ped89" type="ped" depart="178.00">
        <walk edges="B3B2 B1B2 C1B1 C0C1 D0C0 D0bottom3"/>
    </person>
    <person id="ped90" type="ped" depart="180.00">
        <walk edges="A3B3 B3B2 B1B2 B1C1 C1C0"/>
    </person>
    <person id="ped91" type="ped" depart="182.00">
        <walk edges="B2A2 A1A2 A0A1 bottom0A0"/>
    </person>
    <person id="ped92" type="ped" depart="184.00">
        <walk edges="C0B0 C1C0 D1C1"/>
    </person>
    <person id="ped93" type="ped" depart="186.00">
        <walk edges="top2C3 C3B3 B3A3"/>
    </person>
    <person id="ped94" type="ped" depart="188.00">
        <walk edges="top0A3 B3A3 B3B2"/>
    </person>
    <person id="ped95" type="ped" depart="190.00">
        <walk edges="C0C1 C1C2 C2C3 C3top2"/>
    </person>
    <person id="ped96" type="ped" depart="192.00">
        <walk edges="C3D3 B3C3"/>
    </person>
    <person id="ped97" type="ped" depart="194.00">
        <walk edges="C2C1 C2D2 right2D2"/>
    </person>
    <person id="ped98" type="ped" depart="196.00">
        <walk edges="C0D0 D1D0 D1D2 D2D3 D3top3"/>
    </person>
    <person id="ped99" type="ped" depart="198.00">
        <walk edges="A2left2 B2A2 B2C2 C2D2 D2right2"/>
    </person>
    <person id="ped100" type="ped" depart="200.00">
        <walk edges="D2D3 D1D2 D1D0 C0D0"/>
    </person>
    <person id="ped101" type="ped" depart="202.00">
        <walk edges="C1C2 C1B1 B1A1 A2A1"/>
    </person>
    <person id="ped102" type="ped" depart="204.00">
        <walk edges="bottom1B0 C0B0 C1C0"/>
    </person>
    <person id="ped103" type="ped" depart="206.00">
        <walk edges="B1B0 B2B1 B3B2 B3A3 top0A3"/>
    </person>
    <person id="ped104" type="ped" depart="208.00">
        <walk edges="C1C2 D1C1 right1D1"/>
    </person>
    <person id="ped105" type="ped" depart="210.00">
        <walk edges="B1A1 B2B1 B3B2"/>
    </person>
    <person id="ped106" type="ped" depart="212.00">
        <walk edges="B2B1 A2B2 A3A2 left3A3"/>
    </person>
    <person id="ped107" type="ped" depart="214.00">
        <walk edges="D0C0 D1D0 D1right1"/>
    </person>
    <person id="ped108" type="ped" depart="216.00">
        <walk edges="B2A2 B3B2 C3B3 top2C3"/>
    </person>
    <person id="ped109" type="ped" depart="218.00">
        <walk edges="B1C1 C2C1 D2C2"/>
    </person>
    <person id="ped110" type="ped" depart="220.00">
        <walk edges="C3C2 C1C2 C1D1"/>
    </person>
    <person id="ped111" type="ped" depart="222.00">
        <walk edges="left2A2 A2A3 B3A3 C3B3 D3C3"/>
    </person>
    <person id="ped112" type="ped" depart="224.00">
        <walk edges="top1B3 B3B2 B1B2 C1B1 C0C1"/>
    </person>
    <person id="ped113" type="ped" depart="226.00">
        <walk edges="A2A1 A2B2 B1B2 C1B1 D1C1 D1right1"/>
    </person>
    <person id="ped114" type="ped" depart="228.00">
        <walk edges="D3top3 D2D3 C2D2 B2C2"/>
    </person>
    <person id="ped115" type="ped" depart="230.00">
        <walk edges="A2B2 A2A1 left1A1"/>
    </person>
    <person id="ped116" type="ped" depart="232.00">
        <walk edges="A1A0 A1B1 B1C1 D1C1 D2D1"/>
    </person>
    <person id="ped117" type="ped" depart="234.00">
        <walk edges="right2D2 D2C2 C3C2"/>
    </person>
    <person id="ped118" type="ped" depart="236.00">
        <walk edges="B2C2 A2B2"/>
    </person>
    <person id="ped119" type="ped" depart="238.00">
        <walk edges="B3top1 A3B3 A2A3 A1A2"/>
    </person>
    <person id="ped120" type="ped" depart="240.00">
        <walk edges="C0bottom2 B0C0 A0B0 A0bottom0"/>
    </person>
    <person id="ped121" type="ped" depart="242.00">
        <walk edges="C3D3 D3D2 D2D1 D1D0"/>
    </person>
    <person id="ped122" type="ped" depart="244.00">
        <walk edges="A2A1 A2B2 B1B2 C1B1 C0C1 D0C0 D0right0"/>
    </person>
    <person id="ped123" type="ped" depart="246.00">
        <walk edges="D3right3 D3C3 C3B3 B3A3"/>
    </person>
    <person id="ped124" type="ped" depart="248.00">
        <walk edges="D0C0 C0B0 B0A0 A1A0"/>
    </person>
    <person id="ped125" type="ped" depart="250.00">
        <walk edges="B0A0 B1B0 B2B1 B3B2 C3B3 top2C3"/>
    </person>
    <person id="ped126" type="ped" depart="252.00">
        <walk edges="D3C3 C2C3 C2C1 B1C1 B1B0 B0A0 A0bottom0"/>
    </person>
    <person id="ped127" type="ped" depart="254.00">
        <walk edges="C0D0 C0C1 D1C1"/>
    </person>
    <person id="ped128" type="ped" depart="256.00">
        <walk edges="C0B0 C1C0 C2C1 C2C3"/>
    </person>
    <person id="ped129" type="ped" depart="258.00">
        <walk edges="C1B1 D1C1 D0D1 bottom3D0"/>
    </person>
    <person id="ped130" type="ped" depart="260.00">
        <walk edges="B0A0 A0A1 left1A1"/>
    </person>
    <person id="ped131" type="ped" depart="262.00">
        <walk edges="C2C1 B2C2 B3B2 B3A3 A3left3"/>
    </person>
    <person id="ped132" type="ped" depart="264.00">
        <walk edges="B3B2 C3B3 D3C3 D3top3"/>
    </person>
    <person id="ped133" type="ped" depart="266.00">
        <walk edges="B2C2 B1B2 B0B1"/>
    </person>
    <person id="ped134" type="ped" depart="268.00">
        <walk edges="D0bottom3 D1D0 D1D2 right2D2"/>
    </person>
    <person id="ped135" type="ped" depart="270.00">
        <walk edges="A3A2 A2A1 A1A0 A0left0"/>
    </person>
    <person id="ped136" type="ped" depart="272.00">
        <walk edges="B3B2 C3B3 D3C3 D3top3"/>
    </person>
    <person id="ped137" type="ped" depart="274.00">
        <walk edges="A2A3 B2A2 C2B2 D2C2 right2D2"/>
    </person>
    <person id="ped138" type="ped" depart="276.00">
        <walk edges="D1C1 C1B1 B1A1 A1A2"/>
    </person>
    <person id="ped139" type="ped" depart="278.00">
        <walk edges="D2C2 C2C1 C1C0 C0B0"/>
    </person>
    <person id="ped140" type="ped" depart="280.00">
        <walk edges="D0C0 D1D0 D1D2"/>
    </person>
    <person id="ped141" type="ped" depart="282.00">
        <walk edges="B1C1 C2C1 C2C3"/>
    </person>
    <person id="ped142" type="ped" depart="284.00">
        <walk edges="C3top2 C2C3 D2C2 D2right2"/>
    </person>
    <person id="ped143" type="ped" depart="286.00">
        <walk edges="C0bottom2 D0C0 right0D0"/>
    </person>
    <person id="ped144" type="ped" depart="288.00">
        <walk edges="bottom1B0 B0B1 B1C1 C2C1 C2D2 D2D3 D3right3"/>
    </person>
    <person id="ped145" type="ped" depart="290.00">
        <walk edges="B1B2 B1C1 C1C0"/>
    </person>
    <person id="ped146" type="ped" depart="292.00">
        <walk edges="C1C0 D0C0 bottom3D0"/>
    </person>
    <person id="ped147" type="ped" depart="294.00">
        <walk edges="A1left1 left1A1"/>
    </person>
    <person id="ped148" type="ped" depart="296.00">
        <walk edges="B1A1 B1B2 B2C2 C2D2"/>
    </person>
    <person id="ped149" type="ped" depart="298.00">
        <walk edges="top2C3 C3C2 C2C1 C1C0 C0bottom2"/>
    </person>
    <person id="ped150" type="ped" depart="300.00">
        <walk edges="B3A3 B3B2 B1B2 C1B1 D1C1 right1D1"/>
    </person>
    <person id="ped151" type="ped" depart="302.00">
        <walk edges="C0D0 C0C1 C1B1 B1B2 B2B3 B3top1"/>
    </person>
    <person id="ped152" type="ped" depart="304.00">
        <walk edges="D2D3 C2D2 B2C2 A2B2 A1A2"/>
    </person>
    <person id="ped153" type="ped" depart="306.00">
        <walk edges="left1A1 A1A2 A2A3 B3A3 C3B3"/>
    </person>
    <person id="ped154" type="ped" depart="308.00">
        <walk edges="C2B2 B1B2 B0B1 bottom1B0"/>
    </person>
    <person id="ped155" type="ped" depart="310.00">
        <walk edges="bottom2C0 C0C1 C1B1 B1B2 B3B2 A3B3"/>
    </person>
    <person id="ped156" type="ped" depart="312.00">
        <walk edges="C2D2 C2C1 C1C0 C0B0"/>
    </person>
    <person id="ped157" type="ped" depart="314.00">
        <walk edges="D0right0 D0C0 C1C0 B1C1"/>
    </person>
    <person id="ped158" type="ped" depart="316.00">
        <walk edges="A3left3 B3A3 B2B3"/>
    </person>
    <person id="ped159" type="ped" depart="318.00">
        <walk edges="left0A0 B0A0 B1B0 B1B2 B2B3"/>
    </person>
    <person id="ped160" type="ped" depart="320.00">
        <walk edges="A0bottom0 B0A0 B0B1 B1B2 B2B3"/>
    </person>
    <person id="ped161" type="ped" depart="322.00">
        <walk edges="B1C1 B1B2 B3B2 B3A3 A3top0"/>
    </person>
    <person id="ped162" type="ped" depart="324.00">
        <walk edges="C0C1 C1B1 B1A1 A1left1"/>
    </person>
    <person id="ped163" type="ped" depart="326.00">
        <walk edges="C2B2 B2A2"/>
    </person>
    <person id="ped164" type="ped" depart="328.00">
        <walk edges="B1A1 B1C1 C1C0"/>
    </person>
    <person id="ped165" type="ped" depart="330.00">
        <walk edges="C1D1 D0D1"/>
    </person>
    <person id="ped166" type="ped" depart="332.00">
        <walk edges="B3top1 B2B3 B1B2 B0B1 bottom1B0"/>
    </person>
    <person id="ped167" type="ped" depart="334.00">
        <walk edges="D2right2 D2C2 C2B2"/>
    </person>
    <person id="ped168" type="ped" depart="336.00">
        <walk edges="bottom2C0 C0C1 C1B1 B1B2 B3B2 B3A3 A3top0"/>
    </person>
    <person id="ped169" type="ped" depart="338.00">
        <walk edges="B3C3 C3C2 C2C1"/>
    </person>
    <person id="ped170" type="ped" depart="340.00">
        <walk edges="B0B1 B1C1 D1C1"/>
    </person>
    <person id="ped171" type="ped" depart="342.00">
        <walk edges="B1C1 C1D1"/>
    </person>
    <person id="ped172" type="ped" depart="344.00">
        <walk edges="B3C3 B2B3 B2A2 A1A2 A1A0"/>
    </person>
    <person id="ped173" type="ped" depart="346.00">
        <walk edges="D1D0 D2D1 D2C2 C3C2 C3B3"/>
    </person>
    <person id="ped174" type="ped" depart="348.00">
        <walk edges="A2left2 B2A2 C2B2 D2C2 right2D2"/>
    </person>
    <person id="ped175" type="ped" depart="350.00">
        <walk edges="C2B2 C2D2 D2D1 D1D0"/>
    </person>
    <person id="ped176" type="ped" depart="352.00">
        <walk edges="B0bottom1 B0A0 A0A1 A2A1 A2left2"/>
    </person>
    <person id="ped177" type="ped" depart="354.00">
        <walk edges="B3A3 B3B2 A2B2"/>
    </person>
    <person id="ped178" type="ped" depart="356.00">
        <walk edges="right1D1 D1right1"/>
    </person>
    <person id="ped179" type="ped" depart="358.00">
        <walk edges="D1D2 D3D2 C3D3"/>
    </person>
    <person id="ped180" type="ped" depart="360.00">
        <walk edges="right1D1 D1C1 C1B1"/>
    </person>
    <person id="ped181" type="ped" depart="362.00">
        <walk edges="B1A1 A2A1 A3A2 left3A3"/>
    </person>
    <person id="ped182" type="ped" depart="364.00">
        <walk edges="A2A3 B2A2 B1B2 C1B1 C0C1 D0C0 D0bottom3"/>
    </person>
    <person id="ped183" type="ped" depart="366.00">
        <walk edges="D2C2 D2D1 D1C1"/>
    </person>
    <person id="ped184" type="ped" depart="368.00">
        <walk edges="C0B0 B0A0 bottom0A0"/>
    </person>
    <person id="ped185" type="ped" depart="370.00">
        <walk edges="A0left0 B0A0 C0B0 D0C0"/>
    </person>
    <person id="ped186" type="ped" depart="372.00">
        <walk edges="C2C3 B2C2 B2B1"/>
    </person>
    <person id="ped187" type="ped" depart="374.00">
        <walk edges="top3D3 D3C3 B3C3"/>
    </person>
    <person id="ped188" type="ped" depart="376.00">
        <walk edges="D3top3 D2D3 C2D2 C1C2"/>
    </person>
    <person id="ped189" type="ped" depart="378.00">
        <walk edges="D1D2 D1C1 C1B1 B1B2 B2B3"/>
    </person>
    <person id="ped190" type="ped" depart="380.00">
        <walk edges="A2A3 B2A2 B2C2 C1C2"/>
    </person>
    <person id="ped191" type="ped" depart="382.00">
        <walk edges="B0C0 B0B1 B1B2 B2B3"/>
    </person>
</routes>
